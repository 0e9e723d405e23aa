"""The module paths of sb3-erppo 0.1, kept importable after the 0.2 layout (see ``CHANGELOG.md``).

SB3 model zips pickle class paths such as ``sb3_erppo.policies.CentralizedCriticPolicy``, and YAMLs and user code
name them too. Instead of a shim file per old module, one import hook (installed by ``sb3_erppo/__init__.py``) maps
each old path to its new module: ``import sb3_erppo.policies`` returns the very module object
``sb3_erppo.erppo.policies``, so classes unpickled from an old file are the classes of today.

``sb3_erppo.erppo``, ``sb3_erppo.dsa`` and ``sb3_erppo.zoo`` were modules and are packages now: they export the
names their modules had. ``sb3_erppo.survey`` was a module too (the survey command) and is *not* aliased: it is the
function :func:`sb3_erppo.dsa.survey`, and the command is ``sb3-erppo survey`` / ``python -m sb3_erppo.zoo.survey``.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
from types import CodeType, ModuleType

#: old module path -> new module path
MOVED_MODULES: dict[str, str] = {
    "sb3_erppo.policies": "sb3_erppo.erppo.policies",
    "sb3_erppo.buffers": "sb3_erppo.erppo.buffers",
    "sb3_erppo.ambiguity": "sb3_erppo.common.ambiguity",
    "sb3_erppo.checkpoints": "sb3_erppo.common.checkpoints",
    "sb3_erppo.callbacks": "sb3_erppo.dsa.callbacks",
    "sb3_erppo.wrappers": "sb3_erppo.dsa.wrappers",
    "sb3_erppo.plotting": "sb3_erppo.dsa.plotting",
    "sb3_erppo.baselines": "sb3_erppo.ddqn.ddqn",
    "sb3_erppo.search_policies": "sb3_erppo.search.policies",
    "sb3_erppo.resume": "sb3_erppo.zoo.resume",
    "sb3_erppo.fit_dsa": "sb3_erppo.zoo.fit_dsa",
    "sb3_erppo.cli": "sb3_erppo.zoo.cli",
}


class _AliasLoader(importlib.abc.Loader):
    """Hands out the module of the new path for an old one.

    The import system sets ``__spec__`` of whatever ``create_module`` returns to the old path's spec; left so, the
    new module would claim the old name (``importlib.reload`` would then find this loader and do nothing). So
    ``create_module`` remembers the module's own spec and ``exec_module`` puts it back: the module stays the new
    path's, in ``sys.modules`` under both names, one object."""

    def __init__(self, target: str) -> None:
        self.target = target
        self._specs: dict[int, importlib.machinery.ModuleSpec | None] = {}

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        module = importlib.import_module(self.target)
        self._specs[id(module)] = module.__spec__
        return module

    def exec_module(self, module: ModuleType) -> None:  # the target module ran when it was imported
        original = self._specs.pop(id(module), None)
        if original is not None:
            module.__spec__ = original

    # ``python -m <old path>`` (runpy) runs the new module's code as ``__main__``
    def get_code(self, fullname: str) -> CodeType | None:
        spec = importlib.util.find_spec(self.target)
        loader = None if spec is None else spec.loader
        return loader.get_code(self.target) if isinstance(loader, importlib.abc.InspectLoader) else None

    def is_package(self, fullname: str) -> bool:
        return False


class MovedModuleFinder(importlib.abc.MetaPathFinder):
    """Finds the old module paths of :data:`MOVED_MODULES` and hands out the new modules."""

    def find_spec(self, fullname: str, path: object = None, target: object = None) -> importlib.machinery.ModuleSpec | None:
        new = MOVED_MODULES.get(fullname)
        if new is None:
            return None
        return importlib.machinery.ModuleSpec(fullname, _AliasLoader(new))


def install() -> None:
    """Put the finder on ``sys.meta_path`` once (idempotent)."""
    if not any(isinstance(finder, MovedModuleFinder) for finder in sys.meta_path):
        sys.meta_path.append(MovedModuleFinder())
