doc: >
  The default M4 mission (DESIGN.md). Perception runs beside navigation. Goals are taken
  one at a time; for each, a reactive sequence first asks the failure detectors (and the
  energy comparison) whether to leave the ground, and otherwise drives. A fired detector
  halts ground navigation and runs the transform_to_aerial subtree, which flies to the
  goal, lands, transforms back and resets the detectors; ground navigation then resumes
  and confirms the goal. A failed bypass (transform, flight) fails the mission with its
  reason. Ground failures (no path, controller abort) are retried, so that the detectors
  can see them; a controller abort is first met by ground recoveries (clear the map round
  the robot, back up, turn to face the goal, replan: recovery.max_attempts per goal), and
  only when they are spent does it reach the ControllerAborted and RetryLoop detectors.

inputs:
  goals: "the mission's goals not yet started: a tuple of (x, y) in metres, map frame"

subtrees:
  TransformToAerial:
    file: transform_to_aerial.yaml

root:
  parallel: Mission
  policy: success_on_selected
  selected: [Navigate]
  children:
    - sequence: Perception
      memory: false
      children:
        - behaviour: ReadOdometry
        - behaviour: UpdatePerception

    - selector: Navigate
      memory: false
      children:
        - behaviour: AllGoalsReached
        - success_is_running: VisitGoals
          doc: after each goal, go on with the next (AllGoalsReached ends the loop)
          child:
            sequence: VisitGoal
            memory: true
            children:
              - behaviour: NextGoal
              - sequence: NavigateToGoal
                memory: false
                children:
                  - selector: AerialBypass
                    memory: true
                    children:
                      - inverter: StayOnGround
                        child:
                          selector: AerialNeeded
                          memory: false
                          children:
                            - {behaviour: SpinDetector, name: Spin}
                            - {behaviour: StuckDetector, name: Stuck}
                            - {behaviour: NoPathTwiceDetector, name: NoPathTwice}
                            - {behaviour: RetryLoopDetector, name: RetryLoop}
                            - {behaviour: ImpassableDetector, name: Impassable}
                            - {behaviour: ControllerAbortedDetector, name: ControllerAborted}
                            - {behaviour: AerialCheaper}
                      - subtree: TransformToAerial
                        ports: {target: "{/goal}"}
                  - failure_is_running: RetryGround
                    doc: a failed plan or a controller abort is retried; the detectors decide when to stop
                    child:
                      selector: GroundWithRecovery
                      memory: true
                      children:
                        - sequence: GroundNavigation
                          memory: false
                          children:
                            - behaviour: ComputeGroundPath
                            - behaviour: FollowPath
                              doc: its aborts go to the recovery first, which passes them on when spent
                              ports: {abort: "{/controller_abort}"}
                            - behaviour: GoalReached
                        - success_is_failure: RecoverThenRetry
                          doc: after a recovery, ground navigation starts again and replans
                          child:
                            sequence: GroundRecovery
                            memory: true
                            children:
                              - behaviour: RecoveryAllowed
                              - behaviour: ClearCostmapAroundRobot
                              - failure_is_success: TryBackUp
                                child: {behaviour: BackUp}
                              - failure_is_success: TryTurnToGoal
                                child: {behaviour: TurnToGoal}
