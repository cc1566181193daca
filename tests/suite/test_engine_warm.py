"""The local engine's workers start with the imports a run needs (they are forked after the driver made them)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

# A fresh interpreter: the test session has imported highway-env long ago, so only a new process shows what a
# worker inherits. The probe reports what was imported when its task began, before the run would import anything.
PROBE = """
import json, sys
from afsp.suite.engine import run_local

def probe(task):
    return {"highway_env": "highway_env" in sys.modules,
            "closed_loop": "afsp.runtime.closed_loop" in sys.modules}

if __name__ == "__main__":
    assert "highway_env" not in sys.modules
    rows = list(run_local([1, 2, 3, 4], workers=2, worker=probe))
    print(json.dumps(rows))
"""


def test_local_workers_inherit_the_simulator_imports(tmp_path: Path) -> None:
    script = tmp_path / "probe.py"
    script.write_text(PROBE)
    src = str(Path(__file__).resolve().parents[2] / "src")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=120,
                          check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = json.loads(done.stdout.strip().splitlines()[-1])
    assert len(rows) == 4
    assert all(r["highway_env"] and r["closed_loop"] for r in rows)
