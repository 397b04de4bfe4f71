"""cdpsctl's ROS 2 commands (offline): ``urdf`` (the wrist's URDF from the configuration) and
``mcap`` (a telemetry CSV — a recording or a post-mortem — converted to MCAP)."""

from __future__ import annotations

import json
import sys

__all__ = ["register", "CliError"]


class CliError(Exception):
    """Bad input of urdf/mcap: cdpsctl reports it in its one error shape (exit 2)."""

    def __init__(self, message: str, option: str | None = None):
        super().__init__(message)
        self.message, self.option = message, option


def _config(args):
    from controller.config import ConfigError, load_config
    try:
        return load_config(args.config)
    except ConfigError as e:
        raise CliError(f"--config {args.config or 'config/joint.yaml'}: bad configuration: {e}",
                       option="--config") from None


def _urdf(args) -> int:
    from .urdf import urdf_xml
    cfg = _config(args)
    text = urdf_xml(cfg)
    if args.out:
        try:
            with open(args.out, "w", encoding="utf-8") as f:
                f.write(text)
        except OSError as e:
            raise CliError(f"--out {args.out}: cannot write ({e.strerror})", option="--out") from None
    else:
        sys.stdout.write(text)
    return 0


def _mcap(args) -> int:
    from .mcap_io import McapError, csv_to_mcap
    try:
        rows = csv_to_mcap(args.file, args.out)
    except FileNotFoundError:
        raise CliError(f"FILE {args.file}: no such file", option="FILE") from None
    except (McapError, ValueError, OSError) as e:
        raise CliError(f"FILE {args.file}: {e}", option="FILE") from None
    if args.json:
        print(json.dumps({"ok": True, "result": {"path": args.out, "rows": rows}}))
    else:
        print(f"{rows} cycles written to {args.out} (MCAP, ROS 2 schemas)")
    return 0


def register(sub, epilog: str = "") -> None:
    """Add urdf and mcap to cdpsctl's subparsers; ``epilog``: cdpsctl's help epilog."""
    p = sub.add_parser("urdf", help="the wrist's URDF from the configuration (offline)",
                       description="The wrist's URDF (links, joints, limits) from the configuration. Offline.",
                       epilog=epilog)
    p.add_argument("--config", metavar="FILE", help="configuration file (default config/joint.yaml)")
    p.add_argument("--out", metavar="FILE", help="write here instead of standard output")
    p.set_defaults(func=_urdf)
    p = sub.add_parser("mcap", help="convert a telemetry CSV (recording, post-mortem) to MCAP (offline)",
                       description="Convert a telemetry CSV (a recording or a post-mortem) to MCAP with ROS 2 "
                       "schemas (Foxglove, PlotJuggler, ros2 bag). Offline.", epilog=epilog)
    p.add_argument("file", metavar="FILE", help="a CSV of `cdpsctl record` or a post-mortem")
    p.add_argument("--out", required=True, metavar="MCAP", help="the MCAP file to write")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_mcap)
