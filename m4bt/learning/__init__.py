"""Learning from the simulator: ground-truth capability labels and training the traversability CNN.

This package sits above both :mod:`m4bt.perception` (the network and the elevation map the robot
runs) and :mod:`m4bt.sim` (the terrains and the LiDAR that make the training data): it needs
both, and neither of them needs it. The robot never imports it at run time.
"""
