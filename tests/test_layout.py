"""The package layout's promises: what importing a package loads, and that the source states rules, not history."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "rdmemory"


@pytest.mark.parametrize("module", ["rdmemory.vocabulary", "rdmemory.models", "rdmemory.models.memory",
                                    "rdmemory.models.checkpoint", "rdmemory.planning.planner",
                                    "rdmemory.planning.agent", "rdmemory.training.train"])
def test_model_and_planner_do_not_load_the_simulator(module):
    code = f"import sys, {module}; print(sorted(m for m in sys.modules if m.split('.')[0] in ('mujoco', 'mink') "\
           f"or m.startswith('rdmemory.sim')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", f"importing {module} loads {out.strip()}"


def test_vocabulary_loads_nothing_heavy():
    code = "import sys, rdmemory.vocabulary; print(sorted(m for m in ('numpy', 'torch', 'mujoco') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


# A date, or an account of when or in which round of work something changed. History belongs to git and
# CHANGELOG.md; the source says the rule and its reason.
HISTORY = re.compile(
    r"\b20\d\d-\d\d-\d\d\b|\b(until|since|before|after) (the )?(v\d+|\w+ session)\b"
    r"|\b(first|second|third|fourth|fifth) session\b|\bplanning v\d+\b|\bin the v\d+\b"
    r"|\bv\d+ (planning|test|data|run)", re.IGNORECASE)


def test_source_states_rules_not_history():
    found = [f"{p.relative_to(SRC)}:{i}: {line.strip()}" for p in sorted(SRC.rglob("*.py"))
             for i, line in enumerate(p.read_text().splitlines(), 1) if HISTORY.search(line)]
    assert not found, "history in the source (say the rule and name the benchmark instead):\n" + "\n".join(found)
