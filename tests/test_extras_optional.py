"""rlhab runs without the benchmarl extra: nothing `import rlhab` or the CLI loads needs torchrl,
tensordict or benchmarl (they are blocked here as if not installed)."""

from __future__ import annotations

import subprocess
import sys

BLOCK = "import sys\nfor m in ('torchrl', 'tensordict', 'benchmarl'): sys.modules[m] = None\n"


def test_rlhab_and_its_cli_import_without_the_extra():
    code = BLOCK + "import rlhab, rlhab.cli.main, rlhab.jobs, rlhab.bench, rlhab.sweep\nprint('ok')"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


def test_the_integration_says_which_extra_it_needs():
    code = BLOCK + "import rlhab.integrations.torchrl"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode != 0 and "rlhab[benchmarl]" in out.stderr, out.stderr[-2000:]


def test_a_baseline_flight_never_imports_torch(tmp_path):
    """`rlhab baseline` (greedy, no learned value) flies on numpy alone: torch's 2 s import is not paid."""
    code = (
        "import sys\nfrom typer.testing import CliRunner\nfrom rlhab.cli.main import app\n"
        f"r = CliRunner().invoke(app, ['baseline', '--set', 'episode.steps=20', '--set', 'agents=2', '-n', '1', '--out', {str(tmp_path / 'run')!r}])\n"
        "print(r.exit_code, 'torch' in sys.modules)"
    )
    env = {**__import__("os").environ, "RLHAB_HOME": str(tmp_path / "home")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
    assert out.stdout.split() == ["0", "False"], out.stdout[-2000:] + out.stderr[-2000:]
