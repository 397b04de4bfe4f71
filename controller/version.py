"""The installed package's version, and the ``--version`` option of every entry point."""

from __future__ import annotations

import argparse
from importlib import metadata

__all__ = ["DISTRIBUTION", "package_version", "version_text", "add_version_option"]

DISTRIBUTION = "cdps-joint"


def package_version() -> str:
    """The version of the installed distribution (``unknown`` when run from an uninstalled tree)."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "unknown"


def version_text(prog: str, *, protocol: int | None = None) -> str:
    """``prog cdps-joint X.Y.Z`` (+ the API protocol version for the daemon and its client)."""
    text = f"{prog} ({DISTRIBUTION}) {package_version()}"
    return text + (f", API protocol {protocol}" if protocol is not None else "")


def add_version_option(parser: argparse.ArgumentParser, prog: str, *, protocol: int | None = None) -> None:
    """Add ``--version`` (prints version_text and exits 0)."""
    parser.add_argument("--version", action="version", version=version_text(prog, protocol=protocol),
                        help="print the version and exit")
