"""cdpsctl's ROS 2 commands (offline): ``urdf`` (the wrist's URDF from the configuration) and
``mcap`` (a telemetry CSV — a recording or a post-mortem — converted to MCAP)."""

from __future__ import annotations

import json
import sys

__all__ = ["register"]


def _config(args):
    from controller.config import ConfigError, load_config
    try:
        return load_config(args.config)
    except ConfigError as e:
        sys.stderr.write(f"cdpsctl {args.command}: error: bad configuration "
                         f"{args.config or 'config/joint.yaml'}: {e}\n")
        return None


def _urdf(args) -> int:
    from .urdf import urdf_xml
    cfg = _config(args)
    if cfg is None:
        return 2
    text = urdf_xml(cfg)
    if args.out:
        try:
            with open(args.out, "w", encoding="utf-8") as f:
                f.write(text)
        except OSError as e:
            sys.stderr.write(f"cdpsctl urdf: error: --out {args.out}: cannot write ({e.strerror})\n")
            return 2
    else:
        sys.stdout.write(text)
    return 0


def _mcap(args) -> int:
    from .mcap_io import McapError, csv_to_mcap
    try:
        rows = csv_to_mcap(args.file, args.out)
    except FileNotFoundError:
        sys.stderr.write(f"cdpsctl mcap: error: FILE {args.file}: no such file\n")
        return 2
    except (McapError, ValueError, OSError) as e:
        sys.stderr.write(f"cdpsctl mcap: error: FILE {args.file}: {e}\n")
        return 2
    if args.json:
        print(json.dumps({"ok": True, "result": {"path": args.out, "rows": rows}}))
    else:
        print(f"{rows} cycles written to {args.out} (MCAP, ROS 2 schemas)")
    return 0


def register(sub) -> None:
    p = sub.add_parser("urdf", help="the wrist's URDF from the configuration (offline)")
    p.add_argument("--config", metavar="FILE", help="configuration file (default config/joint.yaml)")
    p.add_argument("--out", metavar="FILE", help="write here instead of standard output")
    p.set_defaults(func=_urdf)
    p = sub.add_parser("mcap", help="convert a telemetry CSV (recording, post-mortem) to MCAP (offline)")
    p.add_argument("file", metavar="FILE", help="a CSV of `cdpsctl record` or a post-mortem")
    p.add_argument("--out", required=True, metavar="MCAP")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_mcap)
