"""docs/cli.md is the parser's help (tools/gen_cli_docs), and the generated shell completion
completes commands, sub-commands, options and choices in a real bash."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def test_docs_cli_md_is_the_generated_reference():
    p = subprocess.run([sys.executable, str(ROOT / "tools" / "gen_cli_docs"), "--check"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    text = (ROOT / "docs" / "cli.md").read_text()
    # every command is documented, with its options (an independent list: the README's commands)
    for cmd in ("ik", "fk", "workspace", "status", "info", "enable", "disable", "pretension", "move", "stop",
                "reset", "faults", "watch", "record", "plot", "sim inject", "sim clear", "completion"):
        assert f"## cdpsctl {cmd}\n" in text, cmd
    assert "--speed SPEED" in text and "exit codes:" in text and "18 deg (limits.max_tilt)" in text


def _complete(script: str, line: str) -> list[str]:
    words = line.split(" ")
    bash = f"""{script}
COMP_WORDS=({' '.join(repr(w) if w else "''" for w in words)})
COMP_CWORD={len(words) - 1}
_cdpsctl
printf '%s\\n' "${{COMPREPLY[@]}}"
"""
    p = subprocess.run(["bash", "-c", bash], capture_output=True, text=True, timeout=30)
    assert p.returncode == 0, p.stderr
    return p.stdout.split()


@pytest.mark.skipif(shutil.which("bash") is None, reason="no bash on this machine")
def test_bash_completion_completes_commands_options_and_choices():
    from controller.cli.completion import bash_script
    from controller.cli.offline import build_parser

    script = bash_script(build_parser())
    assert set(_complete(script, "cdpsctl pre")) == {"pretension"}
    assert {"status", "move", "sim", "ik"} <= set(_complete(script, "cdpsctl "))
    assert set(_complete(script, "cdpsctl move --sp")) == {"--speed"}
    assert {"inject", "clear"} <= set(_complete(script, "cdpsctl sim "))
    assert "--drive" in _complete(script, "cdpsctl sim inject --d")
    assert set(_complete(script, "cdpsctl record --format ")) == {"csv", "mcap"}
    assert set(_complete(script, "cdpsctl completion ")) >= {"--help"}


def test_completion_command_prints_the_scripts(capsys):
    from controller.cli.offline import main
    assert main(["completion", "bash"]) == 0
    assert "complete -F _cdpsctl cdpsctl" in capsys.readouterr().out
    assert main(["completion", "zsh"]) == 0
    assert "bashcompinit" in capsys.readouterr().out
