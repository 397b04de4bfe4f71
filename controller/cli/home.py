"""``cdpsctl home``: find the drives' zero (control.homing) through the daemon.

``--fixture``: the joint is pinned at the home pose, the current counts become the home rest
lengths (``--unloaded``: the cables carry no load; else each carries the home statics' tension,
the pretension). Without ``--fixture``: tension homing (drives enabled, each cable wound in
until taut, the four balanced to the pretension at home). Both start from DISABLED and end
there, homed; the result is kept in the daemon's homing file with the drives' identities.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from controller.cli.errors import CliError
from controller.cli.progress import call_with_progress
from controller.service.codes import EXIT_OK

__all__ = ["add_home"]

HOME_TIMEOUT_S = 3600.0    # the daemon ends it first (homing.timeout), answering why


def _home(c, args) -> int:
    a: dict[str, Any] = {}
    if args.unloaded and not args.fixture:
        raise CliError("--unloaded applies to fixture homing only: give --fixture too", option="--unloaded",
                       allowed="--fixture --unloaded")
    if args.fixture:
        a["fixture"] = True
    if args.unloaded:
        a["unloaded"] = True
    if args.json:
        res = c.call("home", a, timeout_s=HOME_TIMEOUT_S)
        print(json.dumps({"ok": True, "result": res}))
        return EXIT_OK
    if not args.fixture:
        print("home: tension homing: drives on, every cable wound in until taut, then balanced to the "
              "pretension at home", flush=True)
    res = call_with_progress(c, "home", HOME_TIMEOUT_S, args=a) if not args.fixture else \
        c.call("home", a, timeout_s=HOME_TIMEOUT_S)
    zero = ", ".join(f"{z * 1e3:.3f}" for z in res.get("zero_lengths_m", ()))
    print(f"homed ({res.get('method')}): DISABLED; zero lengths [{zero}] mm; run `cdpsctl pretension` next")
    if res.get("file_error"):
        print(f"warning: {res['file_error']} (homing required again after a daemon restart)")
    return EXIT_OK


def add_home(add: Callable, common: Callable) -> None:
    """Register ``home`` with online.register's ``add`` and ``_common``."""
    p = add("home", "find the drives' zero: fixture or tension homing (daemon)", _home,
            "Find where count 0 of every drive is, from DISABLED. --fixture: the joint is pinned at the home "
            "pose and the current counts become the home rest lengths (loaded: every cable at the home "
            "statics' tension, the pretension; --unloaded: the cables carry nothing). Without --fixture: "
            "tension homing (the drives enabled, every cable wound in at low speed until it takes up tension, "
            "then the four balanced to the pretension at home lift, which is the home pose). The result is kept "
            "with the drives' identities (0x1018); a drive that reboots, or another drive, needs homing again. "
            "Pretension and moves are refused (code not_homed) until homed.")
    p.add_argument("--fixture", action="store_true", help="the joint is pinned at the home pose")
    p.add_argument("--unloaded", action="store_true", help="with --fixture: the cables carry no load")
    common(p)
