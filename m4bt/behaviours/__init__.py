"""Thin py_trees leaves of the M4 mission; importing this package registers them all.

Modules: :mod:`~m4bt.behaviours.services` (the service protocols and the leaf context),
:mod:`~m4bt.behaviours.base` (the leaf base class), :mod:`~m4bt.behaviours.worker` (the
non-blocking job helper), :mod:`~m4bt.behaviours.signals` (timestamped blackboard values),
:mod:`~m4bt.behaviours.detectors` (pure detector logic), and the leaves in
:mod:`~m4bt.behaviours.navigation`, :mod:`~m4bt.behaviours.aerial`,
:mod:`~m4bt.behaviours.detection` and :mod:`~m4bt.behaviours.recovery`.
"""

from m4bt.behaviours import aerial, detection, navigation, recovery

__all__ = ["aerial", "detection", "navigation", "recovery"]
