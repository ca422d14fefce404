"""The registry of processes: `get_process("cstr")`. A process module registers its :class:`~warp_cstr.process.Process`
with :func:`register`; the package's own are loaded on first lookup. A user's process is named `module:name`
(e.g. `process=my_plants.tank:heated_tank` on the command line): the module is imported, which registers it, and
`name` is looked up; a run records that spec, so that evaluating its controller later imports the module again.
Registering from anywhere before the lookup works as well (then the plain name suffices)."""
from __future__ import annotations

import difflib
import importlib

from ..process import Process

_REGISTRY: dict[str, Process] = {}
BUILT_IN = {"cstr": "warp_cstr.processes.cstr", "vdv": "warp_cstr.processes.vdv"}  # name -> module, imported when first asked for
DEFAULT = "cstr"


def register(process: Process, replace: bool = False) -> Process:
    """Make `process` available under its name; a second process of the same name is refused unless `replace`."""
    if not isinstance(process, Process):
        raise TypeError(f"register: expected a Process, got {type(process).__name__}")
    if process.name in _REGISTRY and _REGISTRY[process.name] is not process and not replace:
        raise ValueError(f"a process named {process.name!r} is registered already")
    _REGISTRY[process.name] = process
    return process


def get_process(name: str = DEFAULT) -> Process:
    """The registered process `name` (the package's own loaded on demand; `module:name` imports the module first);
    an unknown name is an error that lists the known ones."""
    if not isinstance(name, str):
        raise ValueError(f"a process is named by a string (e.g. 'cstr' or 'my_module:my_process'), got {name!r}")
    if ":" in name:
        module, _, name = name.partition(":")
        try:
            importlib.import_module(module)
        except ImportError as e:
            raise ValueError(f"process {module}:{name}: cannot import module {module!r} ({e}); it must be importable "
                             "(installed, or on PYTHONPATH)") from None
    if name not in _REGISTRY and name in BUILT_IN:
        importlib.import_module(BUILT_IN[name])
    if name not in _REGISTRY:
        known = sorted(set(_REGISTRY) | set(BUILT_IN))
        close = difflib.get_close_matches(str(name), known, n=1)
        raise ValueError(f"unknown process {name!r}{f' (did you mean {close[0]}?)' if close else ''}; known: "
                         f"{', '.join(known)} (register your own with warp_cstr.processes.register)")
    return _REGISTRY[name]


def names() -> list[str]:
    """Every process that can be looked up (the built-in ones and those registered)."""
    return sorted(set(_REGISTRY) | set(BUILT_IN))
