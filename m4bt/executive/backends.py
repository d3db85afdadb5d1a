"""What a mission runs on, and the registry where backends register.

A backend (the simulator, a robot over ROS, a later one) describes itself with a
:class:`BackendSpec`: its name (a mission's ``backend:``), the mission keys it adds (the
simulator's ``world:``), the hook that checks them (``m4bt validate`` reports what it returns)
and its factory. Both are ``module:function`` names, imported only when needed, so that
registering a backend costs nothing and a backend whose module is missing is reported as not
available. The executive knows no backend by name: it reads the registry.

The registry holds the specs that m4bt ships (:data:`SHIPPED_SPECS`, each in its backend's
package: ``m4bt/sim/spec.py``, ``m4bt/ros/spec.py``), those that installed packages declare
under the entry-point group ``m4bt.backends`` (a ``module:attribute`` naming a BackendSpec), and
those given to :func:`register_backend` at run time.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Protocol

from m4bt.behaviours.services import Services
from m4bt.clock import Clock
from m4bt.tree import TreeError

ENTRY_POINT_GROUP = "m4bt.backends"
SHIPPED_SPECS = ("m4bt.sim.spec:BACKEND", "m4bt.ros.spec:BACKEND")
"""Where the specs of the backends that m4bt ships live (``module:attribute``)."""
DEFAULT_BACKEND = "sim"
"""The backend of a mission that names none."""


class Backend(Protocol):
    """What a mission runs on: services (with the robot), the clock, and how to wait for time."""

    services: Services
    clock: Clock

    def wait_until(self, time_s: float) -> None:
        """Return once ``clock.now() >= time_s`` (a simulator steps its world until then)."""
        ...

    def close(self) -> None:
        """Release what the backend holds (threads, ports, the simulated world)."""
        ...


BackendFactory = Callable[[Any], Backend]
"""``(Mission) -> Backend``: builds the backend of a loaded mission."""
MissionCheck = Callable[[Any], list[TreeError]]
"""``(Mission) -> [TreeError]``: every problem of the mission's backend keys (empty when fine)."""


@dataclass(frozen=True)
class BackendSpec:
    """One backend, as the registry knows it (see the module docstring)."""

    name: str
    factory: str
    """``module:function`` of its :data:`BackendFactory`."""
    mission_keys: Mapping[str, str] = field(default_factory=dict)
    """The mission keys it adds: key -> what it holds (for readers and error messages)."""
    check: str = ""
    """``module:function`` of its :data:`MissionCheck` ('' : nothing of its own to check). Called
    by ``m4bt validate`` for a mission on this backend, or one that gives any of its keys."""


class BackendUnavailableError(RuntimeError):
    """The mission's backend has no implementation (yet) in this installation."""


_registry: dict[str, BackendSpec] | None = None


def registry() -> dict[str, BackendSpec]:
    """Backend name -> spec: the shipped backends, the installed ones, those registered since."""
    global _registry
    if _registry is None:
        found: dict[str, BackendSpec] = {}
        locations = [*SHIPPED_SPECS, *(entry.value for entry in entry_points(group=ENTRY_POINT_GROUP))]
        for location in locations:
            spec = _load(location)
            if isinstance(spec, BackendSpec):
                found.setdefault(spec.name, spec)
        _registry = found
    return _registry


def register_backend(spec: BackendSpec) -> None:
    """Make ``spec`` known under its name (replacing a spec of the same name)."""
    registry()[spec.name] = spec


def backend_names() -> list[str]:
    """The names of the registered backends (what a mission's ``backend:`` may say)."""
    return list(registry())


def backend_keys() -> dict[str, str]:
    """Every mission key that some backend adds -> what it holds."""
    keys: dict[str, str] = {}
    for spec in registry().values():
        keys |= {key: f"{meaning} ({spec.name} backend)" for key, meaning in spec.mission_keys.items()}
    return keys


def backend_errors(mission: Any, given_keys: set[str]) -> list[TreeError]:
    """What the checks of the mission's backend, and of every backend whose keys it gives, report."""
    errors: list[TreeError] = []
    for spec in registry().values():
        if spec.check and (spec.name == mission.backend or given_keys & set(spec.mission_keys)):
            check: MissionCheck = _load(spec.check)
            errors += check(mission)
    return errors


def resolve_backend(name: str) -> BackendFactory:
    """The factory of backend ``name``; :class:`BackendUnavailableError` when its module does not exist."""
    spec = registry().get(name)
    if spec is None:
        raise BackendUnavailableError(f"unknown backend '{name}' (known: {', '.join(registry())})")
    try:
        factory: BackendFactory = _load(spec.factory)
    except ModuleNotFoundError as error:
        module_name = spec.factory.split(":")[0]
        missing = error.name or ""
        if module_name == missing or module_name.startswith(missing + "."):
            raise BackendUnavailableError(
                f"no '{name}' backend is available yet: its module {module_name} does not exist "
                f"in this installation (the {name} backend arrives with its own issue)"
            ) from None
        raise
    return factory


def _load(location: str) -> Any:
    module_name, _, attribute = location.partition(":")
    return getattr(importlib.import_module(module_name), attribute)
