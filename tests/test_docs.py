"""The README and the docs pages say what is true: the test command CI runs, the install order, a quickstart that
runs, links that resolve, and commands that exist."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]


def _fenced(text: str, language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", text, flags=re.S | re.M)


def _section(text: str, title: str) -> str:
    start = text.index(f"\n## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start:] if end < 0 else text[start:end]


def test_readme_names_the_test_command_that_ci_runs():
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()
          if line.strip() and not line.lstrip().startswith("#")]
    command = ci[-1]
    assert command == "python -m pytest -n 2 -q"
    tests = _section(README.read_text(), "Tests")
    assert command in tests and "bash .ci/run" in tests


def test_readme_installs_torch_before_the_package():
    install = _section(README.read_text(), "Install")
    torch, package = install.index("pip install torch==2.13.0"), install.index('pip install -e ".[test,zoo,bench]"')
    assert torch < package
    assert "bash scripts/setup.sh" in install
    setup = (ROOT / "scripts" / "setup.sh").read_text()
    assert setup.index("torch==2.13.0") < setup.index("pip install -q -e")


def test_readme_is_short():
    lines = README.read_text().splitlines()
    assert len(lines) <= 150
    assert max(len(line) for line in lines if not line.startswith("|")) <= 127


def test_readme_quickstart_runs(tmp_path):
    (code,) = _fenced(_section(README.read_text(), "Quickstart"), "python")
    assert "AmbiguityObservation" in code and "make_vec_env" in code and "ERPPO(" in code
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    result = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip().splitlines()[-1] == "(20, 3)"  # 4 oceans × 5 UAVs, 3 action components
    assert (tmp_path / "erppo_maritime.zip").exists()


def _slug(heading: str) -> str:
    """GitHub's anchor of a markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower().replace("`", ""))
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    text = re.sub(r"^```.*?^```", "", path.read_text(), flags=re.S | re.M)
    return {_slug(m) for m in re.findall(r"^#+ (.+)$", text, flags=re.M)}


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_relative_links_resolve(page: Path):
    text = re.sub(r"^```.*?^```", "", page.read_text(), flags=re.S | re.M)
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+://", target):
            continue
        path, _, anchor = target.partition("#")
        resolved = (page.parent / path).resolve() if path else page
        assert resolved.exists(), f"{page.name}: link to {target} does not resolve"
        if anchor and resolved.suffix == ".md":
            assert anchor in _anchors(resolved), f"{page.name}: no heading #{anchor} in {resolved.name}"


def test_commands_in_the_docs_exist():
    from sb3_erppo.zoo.cli import COMMANDS

    modules, subcommands = set(), set()
    for page in PAGES:
        for block in _fenced(page.read_text(), "bash"):
            modules |= set(re.findall(r"python -m (sb3_erppo[\w.]*)", block))
            subcommands |= set(re.findall(r"sb3-erppo ([\w-]+)", block))
    assert "sb3_erppo.train" in modules and "sb3_erppo.enjoy" in modules
    for module in sorted(modules):
        spec = importlib.util.find_spec(module)
        assert spec is not None and spec.origin and spec.origin.endswith(".py"), f"python -m {module} does not exist"
    assert subcommands and subcommands <= set(COMMANDS), subcommands - set(COMMANDS)


def test_docs_show_the_new_module_paths():
    old = re.compile(r"sb3_erppo\.(policies|buffers|wrappers|callbacks|plotting|ambiguity|checkpoints|search_policies"
                     r"|baselines|resume|fit_dsa|cli)\b")
    for page in PAGES:
        if page.name == "workflow.md":  # its table maps the 0.1 paths to today's
            continue
        text = page.read_text()
        if page == README:
            text = text.replace("The 0.1 module paths (`sb3_erppo.policies`, `sb3_erppo.wrappers`, ...)", "")
        assert not old.search(text), f"{page.name}: {old.search(text).group(0)}"
    for example in sorted((ROOT / "examples").glob("*.py")):
        assert not old.search(example.read_text()), example.name
