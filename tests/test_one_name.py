import pytest

"""One name per concept: each of these type names is defined once per layer that may not share it."""

import ast
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("hil", "firmware_model", "mocap_bridge", "safety", "trajectories")
# name -> the modules that define it: Vec3 once for firmware_model/mocap_bridge/hil and once for safety,
# which may not import firmware_model (tests/test_structure.py FORBIDDEN)
OWNERS = {
    "Vec3": {"firmware_model/wire/frames.py", "safety/profile.py"},
    "FlightMode": {"hil/vehicle/interface.py"},  # the autopilot-neutral one; PX4's is Px4Mode
    "Px4Mode": {"firmware_model/wire/px4.py"},
    "Outcome": {"hil/session/outcome.py"},
    "Progress": {"hil/fly/progress.py"},
    "RunResult": {"hil/batch/campaign.py"},
}


def _definitions() -> dict[str, set[str]]:
    found: dict[str, set[str]] = defaultdict(set)
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            rel = path.relative_to(ROOT).as_posix()
            for node in ast.parse(path.read_text(encoding="utf-8")).body:
                if isinstance(node, ast.ClassDef):
                    found[node.name].add(rel)
                targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(
                    node, ast.AnnAssign) else []
                for t in targets:
                    if isinstance(t, ast.Name):
                        found[t.id].add(rel)
    return found


@pytest.mark.unit
def test_each_concept_is_defined_by_its_one_owner():
    defined = _definitions()
    assert {name: defined[name] for name in OWNERS} == OWNERS
