"""The mission executive: missions from their files, the runner that ticks their trees, backends, events.

* :mod:`m4bt.executive.mission`: a mission file read and checked (``load_mission``);
* :mod:`m4bt.executive.backends`: what a mission runs on, and the registry where backends register;
* :mod:`m4bt.executive.runner`: the tree ticked at its rate to an outcome with a reason
  (:class:`~m4bt.executive.runner.Executive`, :func:`~m4bt.executive.runner.run_mission`);
* :mod:`m4bt.executive.events`: the run's event log (``events.jsonl``);
(``m4bt run`` is :mod:`m4bt.run`, above the executive: it writes the run folder with :mod:`m4bt.report`.)
"""
