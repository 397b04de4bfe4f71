"""tools/paper_figures writes the three sweeps; their data carry the paper's statements."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_paper_figures_written(tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "paper_figures.py"), "--out", str(tmp_path), "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    for name in ("fig5", "fig6", "fig7"):
        assert (tmp_path / f"{name}.png").stat().st_size > 20_000
    data = json.loads(r.stdout.strip().splitlines()[-1])
    # 23.5 N in every cable at the start of Figs. 6 and 7 (home)
    for key in ("fig6_fixed", "fig7_fixed", "fig6_auto"):
        assert all(abs(t - 23.5) < 1e-6 for t in data[key][0][2:])
    # Fig. 6 fixed lift: 2 and 4 rise, 1 and 3 fall
    first, last = data["fig6_fixed"][0], data["fig6_fixed"][-1]
    assert last[3] > first[3] and last[5] > first[5] and last[2] < first[2] and last[4] < first[4]
    # auto-lift holds the slackest cable at the pretension along every sweep
    for key in ("fig5_auto", "fig6_auto", "fig7_auto"):
        assert all(abs(min(r[2:]) - 23.5) < 1e-6 for r in data[key])
