"""Shell completion for cdpsctl, generated from its argparse parser (no extra dependency: the
script is a table of commands, options and choices), and the Markdown reference docs/cli.md
(tools/gen_cli_docs writes it; tests/test_cli_docs.py checks it is current).

``cdpsctl completion bash > /etc/bash_completion.d/cdpsctl`` or, in ~/.zshrc,
``eval "$(cdpsctl completion zsh)"``.
"""

from __future__ import annotations

import argparse
import os

__all__ = ["command_table", "bash_script", "zsh_script", "markdown"]


def _subparsers(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    return {}


def command_table(ap: argparse.ArgumentParser, prefix: str = "") -> dict[str, tuple[list[str], dict[str, list[str]]]]:
    """``{"move": (options, {option: choices}), "sim inject": ...}`` of every (sub)command."""
    out: dict[str, tuple[list[str], dict[str, list[str]]]] = {}
    for name, sp in _subparsers(ap).items():
        key = f"{prefix}{name}"
        opts, choices = [], {}
        for a in sp._actions:
            opts += [o for o in a.option_strings if o.startswith("--")]
            if a.option_strings and a.choices and not isinstance(a, argparse._SubParsersAction):
                for o in a.option_strings:
                    choices[o] = [str(c) for c in a.choices]
        out[key] = (opts, choices)
        out.update(command_table(sp, prefix=f"{key} "))
    return out


def bash_script(ap: argparse.ArgumentParser) -> str:
    """A bash completion function for cdpsctl (commands, sub-commands, options, choices, files)."""
    table = command_table(ap)
    top = " ".join(k for k in table if " " not in k)
    cases = []
    for key, (opts, choices) in table.items():
        subs = " ".join(k.split(" ", 1)[1] for k in table if k.startswith(key + " ") and k.count(" ") == 1)
        choice_cases = "".join(f"        {o}) COMPREPLY=($(compgen -W '{' '.join(c)}' -- \"$cur\")); return;;\n"
                               for o, c in choices.items())
        cases.append(f"    '{key}')\n      case \"$prev\" in\n{choice_cases}"
                     f"        --config|--socket|--out|--plot) COMPREPLY=($(compgen -f -- \"$cur\")); return;;\n"
                     f"      esac\n      words_='{' '.join(opts)} {subs}';;")
    return ("# bash completion for cdpsctl (generated from its parser: `cdpsctl completion bash`)\n"
            "_cdpsctl() {\n"
            "  local cur prev cmd w\n"
            "  cur=\"${COMP_WORDS[COMP_CWORD]}\"; prev=\"${COMP_WORDS[COMP_CWORD-1]}\"; cmd=\"\"\n"
            "  for w in \"${COMP_WORDS[@]:1:COMP_CWORD-1}\"; do\n"
            "    case \"$w\" in -*) ;; *) if [ -z \"$cmd\" ]; then cmd=\"$w\"; "
            "elif [ \"$cmd\" = sim ]; then cmd=\"sim $w\"; fi;; esac\n"
            "  done\n"
            "  local words_\n"
            "  case \"$cmd\" in\n"
            f"    '') words_='{top} --help --version --verbose';;\n"
            + "\n".join(cases) + "\n"
            "    *) COMPREPLY=($(compgen -f -- \"$cur\")); return;;\n"
            "  esac\n"
            "  COMPREPLY=($(compgen -W \"$words_\" -- \"$cur\"))\n"
            "  [ ${#COMPREPLY[@]} -eq 0 ] && COMPREPLY=($(compgen -f -- \"$cur\"))\n"
            "}\n"
            "complete -F _cdpsctl cdpsctl\n")


def zsh_script(ap: argparse.ArgumentParser) -> str:
    """zsh: the bash function through bashcompinit."""
    return ("# zsh completion for cdpsctl (generated: `eval \"$(cdpsctl completion zsh)\"`)\n"
            "autoload -U +X compinit && compinit\nautoload -U +X bashcompinit && bashcompinit\n"
            + bash_script(ap))


def markdown(ap: argparse.ArgumentParser) -> str:
    """docs/cli.md: every command's --help, as argparse prints it at 100 columns."""
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"
    try:
        parts = ["# cdpsctl command reference", "",
                 "Generated from the parser by `tools/gen_cli_docs` (tests/test_cli_docs.py checks it is "
                 "current); the ranges are those of the packaged default configuration.", "",
                 "## cdpsctl", "", "```text", ap.format_help().rstrip(), "```", ""]

        def walk(p: argparse.ArgumentParser, name: str) -> None:
            for sub, sp in _subparsers(p).items():
                full = f"{name} {sub}"
                parts.extend([f"## {full}", "", "```text", sp.format_help().rstrip(), "```", ""])
                walk(sp, full)

        walk(ap, "cdpsctl")
        return "\n".join(parts)
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old
