"""Import the plugins that a mission or tree file lists, and nothing else.

A plugin is one of two things, and any other name is refused before anything is imported:

* a module that an installed distribution declares in the entry-point group
  :data:`ENTRY_POINT_GROUP` (named by the entry point's name or by its module);
* a ``.py`` file in the folder of the file that lists it (named ``my_leaves`` or ``my_leaves.py``).

So validating a file that someone sent can run only code that was installed on purpose or that
lies beside the file, never a module of the standard library or of the environment chosen by name.
A plugin that raises, or calls ``sys.exit``, while it is imported gives an error, not an exit.
"""

from __future__ import annotations

import importlib
import importlib.util
import re
import sys
from collections.abc import Iterable, Sequence
from importlib.metadata import entry_points
from pathlib import Path
from types import ModuleType

from m4bt.tree.errors import Location, TreeError

ENTRY_POINT_GROUP = "m4bt.plugins"
"""The entry-point group in which an installed distribution declares its behaviour modules."""

PLUGIN_KINDS = (
    f"an installed plugin (a module of the entry-point group '{ENTRY_POINT_GROUP}') "
    "or a .py file in the same folder as this file"
)
"""What a plugin may be, as the errors say it."""

_MODULE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")
_FILE_STEM = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_SHOWN_NAME_CHARS = 80


def _shown(name: object) -> str:
    """``name`` as messages print it: escaped, and cut to a readable length."""
    text = ascii(name)
    return text if len(text) <= _SHOWN_NAME_CHARS else text[: _SHOWN_NAME_CHARS - 3] + "..."


def installed_plugins() -> dict[str, str]:
    """Plugin name -> module of every entry point in :data:`ENTRY_POINT_GROUP` (by name and by module)."""
    modules: dict[str, str] = {}
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        modules[entry.name] = entry.module
        modules[entry.module] = entry.module
    return modules


def _file_beside(name: str, folder: Path | None) -> Path | None:
    """The plugin file ``folder/name.py`` when ``name`` names one that really lies in ``folder``."""
    if folder is None:
        return None
    stem = name.removesuffix(".py")
    if not _FILE_STEM.fullmatch(stem):
        return None
    candidate = folder / f"{stem}.py"
    if not candidate.is_file():
        return None
    resolved = candidate.resolve()
    return resolved if resolved.parent == folder.resolve() else None  # no link out of the folder


def _import_file(path: Path) -> ModuleType:
    """Import the plugin file ``path`` once, under a private module name (it shadows no other module)."""
    key = f"m4bt_plugin:{path}"
    if key in sys.modules:
        return sys.modules[key]
    spec = importlib.util.spec_from_file_location(key, path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[key] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[key]
        raise
    return module


def import_plugins(
    modules: Iterable[str], where: Location | Sequence[Location], folder: Path | None = None
) -> list[TreeError]:
    """Import each plugin; returns one error per plugin that is refused or cannot be imported.

    Importing a plugin runs its ``register_behaviour`` decorators. ``where`` is the location of
    each name (one location for all, or one per name) for the errors; ``folder`` is the folder of
    the file that lists the plugins, where plugin files may lie (None: installed plugins only).
    """
    names = list(modules)
    locations = [where] * len(names) if isinstance(where, Location) else list(where)
    errors = []
    installed: dict[str, str] | None = None
    for name, loc in zip(names, locations, strict=True):
        if not isinstance(name, str) or not _MODULE.fullmatch(name.removesuffix(".py")):
            errors.append(
                TreeError.at(
                    loc,
                    f"invalid plugin module name {_shown(name)}",
                    expected=PLUGIN_KINDS,
                    found=_shown(name),
                )
            )
            continue
        path = _file_beside(name, folder)
        module_name = None
        if path is None:
            installed = installed_plugins() if installed is None else installed
            module_name = installed.get(name)
        if path is None and module_name is None:
            errors.append(
                TreeError.at(
                    loc,
                    f"plugin module '{name}' not found",
                    expected=PLUGIN_KINDS + "; nothing else is imported",
                    found=name,
                )
            )
            continue
        try:
            if path is not None:
                _import_file(path)
            else:
                importlib.import_module(str(module_name))
        except SystemExit as error:
            errors.append(
                TreeError.at(
                    loc, f"plugin '{name}' called sys.exit({_shown(error.code)}) while imported", found=name
                )
            )
        except Exception as error:
            message = _shown(str(error))[1:-1]
            errors.append(
                TreeError.at(
                    loc, f"plugin '{name}' failed to import: {type(error).__name__}: {message}", found=name
                )
            )
    return errors
