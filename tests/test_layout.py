"""Layout of sb3_erppo: the layers import downwards only (lazy imports inside functions included), no circle, and the
public names of 0.1 keep working (the function ``sb3_erppo.survey`` among them)."""

from __future__ import annotations

import ast
import importlib
import sys
from pathlib import Path

import pytest

from tests.test_maritime_layout import find_cycle

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "sb3_erppo"

#: package -> what it must never import, not even lazily (the issue's layering: algorithm < DSA < workflow)
FORBIDDEN = {
    "sb3_erppo.erppo": ("sb3_erppo.zoo", "sb3_erppo.dsa", "sb3_erppo.search", "maritime_env"),
    "sb3_erppo.ddqn": ("sb3_erppo.zoo", "sb3_erppo.dsa", "sb3_erppo.search", "maritime_env"),
    "sb3_erppo.common": ("sb3_erppo.zoo", "sb3_erppo.dsa", "sb3_erppo.erppo", "sb3_erppo.search", "maritime_env"),
    "sb3_erppo.dsa": ("sb3_erppo.zoo", "sb3_erppo.search"),
    "sb3_erppo.search": ("sb3_erppo.zoo", "sb3_erppo.dsa"),
}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """Every module ``path`` imports, anywhere in the file; ``from a import b`` counts as ``a.b`` (a module or a
    name of ``a``: both import ``a``)."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                module = ".".join([*base, node.module] if node.module else base)
            else:
                module = node.module or ""
            found.add(module)
            found.update(f"{module}.{alias.name}" for alias in node.names)
    return found


def _files(package: str) -> list[Path]:
    return sorted((ROOT / package.replace(".", "/")).rglob("*.py"))


def test_the_parser_sees_lazy_and_relative_imports(tmp_path: Path) -> None:
    folder = tmp_path / "sb3_erppo" / "erppo"
    folder.mkdir(parents=True)
    source = folder / "erppo.py"
    source.write_text("def save(self):\n    from sb3_erppo.dsa import DSALearner\n\nfrom ..zoo import run\n")
    import tests.test_layout as layout

    original = layout.ROOT
    layout.ROOT = tmp_path
    try:
        found = imports_of(source)
    finally:
        layout.ROOT = original
    assert {"sb3_erppo.dsa", "sb3_erppo.dsa.DSALearner", "sb3_erppo.zoo", "sb3_erppo.zoo.run"} <= found


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_lower_layers_never_import_upper_ones(package: str) -> None:
    offences = []
    for path in _files(package):
        for imported in sorted(imports_of(path)):
            if imported == "sb3_erppo" or any(imported == f or imported.startswith(f + ".") for f in FORBIDDEN[package]):
                offences.append(f"{path.relative_to(ROOT)} imports {imported}")
    assert not offences, "\n".join(offences)


def test_no_import_circle_between_sb3_erppo_modules() -> None:
    modules = {module_name(p) for p in PACKAGE.rglob("*.py")}
    graph = {}
    for path in PACKAGE.rglob("*.py"):
        this = module_name(path)
        targets = set()
        for imported in imports_of(path):
            # the deepest module the import names (``from a.b import c`` imports a.b, or a.b.c when that is a module)
            while imported and imported not in modules:
                imported = imported.rpartition(".")[0]
            if imported and imported != this and not this.startswith(imported + "."):
                targets.add(imported)
        graph[this] = targets
    graph.pop("sb3_erppo", None)  # the package's __init__ gathers the public names from every layer
    graph = {k: v - {"sb3_erppo"} for k, v in graph.items()}
    assert find_cycle(graph) is None, find_cycle(graph)


def test_the_public_names_keep_working() -> None:
    from sb3_erppo import (
        ERPPO,
        AmbiguityObservation,
        CentralizedCriticPolicy,
        DetectionDataset,
        DSACallback,
        DSALearner,
        survey,
    )

    homes = {ERPPO: "sb3_erppo.erppo.erppo", CentralizedCriticPolicy: "sb3_erppo.erppo.policies",
             AmbiguityObservation: "sb3_erppo.dsa.wrappers", DSACallback: "sb3_erppo.dsa.callbacks",
             DSALearner: "sb3_erppo.dsa.learner", DetectionDataset: "sb3_erppo.dsa.dataset",
             survey: "sb3_erppo.dsa.surveying"}
    assert {obj.__module__ for obj in homes} == set(homes.values())
    assert all(obj.__module__ == home for obj, home in homes.items())


def test_survey_stays_the_function_after_every_command_is_imported() -> None:
    import sb3_erppo

    for name in ("sb3_erppo.train", "sb3_erppo.enjoy", "sb3_erppo.plot", "sb3_erppo.demo", "sb3_erppo.zoo.cli",
                 "sb3_erppo.zoo.survey", "sb3_erppo.zoo.fit_dsa", "sb3_erppo.zoo.resume", "sb3_erppo.zoo.run",
                 "sb3_erppo.fit_dsa", "sb3_erppo.cli", "sb3_erppo.resume"):
        importlib.import_module(name)
    assert callable(sb3_erppo.survey) and sb3_erppo.survey.__module__ == "sb3_erppo.dsa.surveying"
    assert sb3_erppo.dsa.survey is sb3_erppo.survey


@pytest.mark.parametrize("old, new", [
    ("sb3_erppo.policies", "sb3_erppo.erppo.policies"),
    ("sb3_erppo.buffers", "sb3_erppo.erppo.buffers"),
    ("sb3_erppo.wrappers", "sb3_erppo.dsa.wrappers"),
    ("sb3_erppo.callbacks", "sb3_erppo.dsa.callbacks"),
    ("sb3_erppo.plotting", "sb3_erppo.dsa.plotting"),
    ("sb3_erppo.ambiguity", "sb3_erppo.common.ambiguity"),
    ("sb3_erppo.checkpoints", "sb3_erppo.common.checkpoints"),
    ("sb3_erppo.search_policies", "sb3_erppo.search.policies"),
    ("sb3_erppo.baselines", "sb3_erppo.ddqn.ddqn"),
])
def test_old_module_paths_are_the_new_modules(old: str, new: str) -> None:
    module = importlib.import_module(old)
    assert module is importlib.import_module(new) and sys.modules[old] is module
    assert module.__spec__.name == new and module.__name__ == new  # the old path does not take the module over


def test_a_moved_module_still_reloads(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``importlib.reload`` re-executes the new module (the alias's spec would make it a silent no-op), and the old
    path keeps naming the same object."""
    from sb3_erppo import _compat

    (tmp_path / "compat_probe_target.py").write_text("RUNS = globals().get('RUNS', 0) + 1\nVALUE = 'fresh'\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(_compat.MOVED_MODULES, "sb3_erppo.compat_probe_old", "compat_probe_target")
    for name in ("compat_probe_target", "sb3_erppo.compat_probe_old"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    old = importlib.import_module("sb3_erppo.compat_probe_old")
    try:
        new = sys.modules["compat_probe_target"]
        assert old is new and old.__spec__.name == "compat_probe_target" and old.RUNS == 1
        old.VALUE = "stale"
        assert importlib.reload(new) is new
        assert (new.RUNS, new.VALUE, new.__spec__.name) == (2, "fresh", "compat_probe_target")
        assert importlib.reload(old) is new and new.RUNS == 3  # reloading through the old name reloads the new module
        assert sys.modules["sb3_erppo.compat_probe_old"] is new is importlib.import_module("sb3_erppo.compat_probe_old")
    finally:
        import sb3_erppo

        sys.modules.pop("sb3_erppo.compat_probe_old", None)
        sys.modules.pop("compat_probe_target", None)
        if hasattr(sb3_erppo, "compat_probe_old"):
            delattr(sb3_erppo, "compat_probe_old")



def test_old_names_of_the_former_modules() -> None:
    from sb3_erppo.dsa import DSALearner, atomic_write, records_from_infos, roc_auc  # noqa: F401  (0.1's sb3_erppo.dsa)
    from sb3_erppo.erppo import ER_ENTROPIES, ER_GATINGS, ERPPO  # noqa: F401  (0.1's sb3_erppo.erppo)
    from sb3_erppo.zoo import (  # noqa: F401  (0.1's sb3_erppo.zoo)
        HYPERPARAMS_DIR,
        MARITIME_ENV_IDS,
        MaritimeExperimentManager,
        install,
        sample_erppo_params,
    )

    assert MARITIME_ENV_IDS["MaritimeSearch-v1"] == {"action_type": "continuous"}
    assert MARITIME_ENV_IDS["MaritimeSearch-v0"] == {"action_type": "continuous", "belief_map": False, "reward": "detections",
                                                 "altitude_control": "rate"}
    assert callable(sample_erppo_params) and Path(HYPERPARAMS_DIR, "erppo.yml").is_file()
    import sb3_erppo.zoo as zoo

    for removed in ("n_uavs_of", "DSA_DEFAULTS", "ZOO_KEYS", "SCHEDULE_KEYS", "ZOO_FALLBACK"):  # CHANGELOG.md: removed
        assert not hasattr(zoo, removed)
