"""Where the configuration is read from and where the daemon's files are written: one copy of
each search order.

Configuration: ``--config FILE``, then ``$CDPS_CONFIG``, then ``/etc/cdps/joint.yaml``, then the
default shipped in the package (``controller/data/joint.yaml``, read with importlib.resources).
A file named by ``--config`` or ``$CDPS_CONFIG`` must exist: a typo never falls through to
another file silently.

State (post-mortems, bus traces given as ``default`` in the configuration): ``$STATE_DIRECTORY``
(set by systemd's ``StateDirectory=cdps``: /var/lib/cdps), else /var/lib/cdps for root, else
``$XDG_STATE_HOME/cdps`` (~/.local/state/cdps) for a user: never next to the configuration file
of a system install (/etc/cdps) nor inside the installed package.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

__all__ = ["ENV_CONFIG", "SYSTEM_CONFIG", "ConfigSource", "packaged", "find_config", "state_dir",
           "ORIGIN_CLI", "ORIGIN_ENV", "ORIGIN_SYSTEM", "ORIGIN_PACKAGED"]

ENV_CONFIG = "CDPS_CONFIG"
SYSTEM_CONFIG = Path("/etc/cdps/joint.yaml")

ORIGIN_CLI = "--config"
ORIGIN_ENV = "$" + ENV_CONFIG
ORIGIN_SYSTEM = str(SYSTEM_CONFIG)
ORIGIN_PACKAGED = "packaged default"


@dataclass(frozen=True, slots=True)
class ConfigSource:
    """The configuration file chosen (absolute path) and which step of the order chose it."""

    path: Path
    origin: str  # ORIGIN_CLI | ORIGIN_ENV | ORIGIN_SYSTEM | ORIGIN_PACKAGED

    def describe(self) -> str:
        return f"{self.path} ({self.origin})"


def packaged(name: str = "joint.yaml") -> Path:
    """The file ``name`` of the package data (controller/data) as a filesystem path."""
    res = resources.files("controller.data").joinpath(name)
    path = Path(os.fspath(res))  # installed packages are plain directories (pip never zips)
    return path


def find_config(cli: str | os.PathLike | None = None, *, env: Mapping[str, str] | None = None,
                system: Path = SYSTEM_CONFIG) -> ConfigSource:
    """The configuration to load, by the order of this module's docstring."""
    env = os.environ if env is None else env
    if cli is not None and str(cli) != "":
        return ConfigSource(Path(cli).absolute(), ORIGIN_CLI)
    if env.get(ENV_CONFIG):
        return ConfigSource(Path(env[ENV_CONFIG]).absolute(), ORIGIN_ENV)
    if system.is_file():
        return ConfigSource(system, ORIGIN_SYSTEM if system == SYSTEM_CONFIG else str(system))
    return ConfigSource(packaged("joint.yaml"), ORIGIN_PACKAGED)


def state_dir(*, env: Mapping[str, str] | None = None, euid: int | None = None) -> Path:
    """The directory for the daemon's written files, by the order of this module's docstring."""
    env = os.environ if env is None else env
    sd = env.get("STATE_DIRECTORY", "")
    if sd:
        return Path(sd.split(":")[0])  # systemd lists one path per StateDirectory= entry
    if (os.geteuid() if euid is None else euid) == 0:
        return Path("/var/lib/cdps")
    xdg = env.get("XDG_STATE_HOME", "")
    base = Path(xdg) if xdg and os.path.isabs(xdg) else Path(env.get("HOME") or Path.home()) / ".local" / "state"
    return base / "cdps"
