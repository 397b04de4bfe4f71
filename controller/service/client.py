"""A blocking client of cdpsd's socket API (used by cdpsctl, tests and tools).

``Client(path).call("move", {"roll_rad": 0.0873})`` returns the reply's ``result`` or raises
``CommandFailed`` (the daemon's error code, field and message); ``DaemonNotRunning`` when
nothing listens on the socket, with the command that starts the daemon.
"""

from __future__ import annotations

import errno
import itertools
import os
import socket
import stat
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from controller.service import api

__all__ = ["Client", "ClientError", "DaemonNotRunning", "BadSocketPath", "CommandFailed", "ProtocolError",
           "MAX_REPLY_BYTES"]

MAX_REPLY_BYTES = 16 * 1024 * 1024


class ClientError(Exception):
    """Base of the client's errors."""


class DaemonNotRunning(ClientError):
    """No cdpsd answers on the socket."""

    def __init__(self, path: Path, why: str):
        self.path = path
        super().__init__(
            f"cdpsd is not running (no daemon on {path}: {why}). Start it with `cdpsd --sim` "
            f"(simulated drives, no hardware) or `cdpsd --config FILE` (real drives); "
            f"give cdpsctl the same --socket/--config if the daemon uses another socket.")


class BadSocketPath(ClientError):
    """The socket path names something that is not a socket (a regular file, a directory)."""

    def __init__(self, path: Path, what: str):
        self.path = path
        super().__init__(f"{path} is {what}, not cdpsd's socket; give the socket cdpsd listens on "
                         f"(its start-up log names it; see `cdpsctl --help` for the lookup order)")


class ProtocolError(ClientError):
    """The daemon's reply was not a v1 reply, or the connection broke mid-reply."""


class CommandFailed(ClientError):
    """The daemon answered ok: false."""

    def __init__(self, cmd: str, error: Mapping[str, Any]):
        self.cmd = cmd
        self.code = str(error.get("code", "error"))
        self.field = error.get("field")
        self.message = str(error.get("message", ""))
        self.error = dict(error)
        super().__init__(f"{cmd}: {self.message}" + (f" [{self.code}]" if self.code else ""))


class Client:
    """One connection to cdpsd; requests are answered in order."""

    def __init__(self, path: str | os.PathLike | None = None, timeout_s: float = 10.0):
        self.path = Path(path) if path is not None else api.resolve_socket_path(client=True)
        self.timeout_s = timeout_s
        self._sock: socket.socket | None = None
        self._buf = bytearray()
        self._ids = itertools.count(1)

    def connect(self) -> Client:
        if self._sock is not None:
            return self
        try:
            mode = os.stat(self.path).st_mode
        except OSError:
            mode = None  # missing or unreachable: connect() below says which
        if mode is not None and not stat.S_ISSOCK(mode):
            raise BadSocketPath(self.path, "a directory" if stat.S_ISDIR(mode) else
                                "a regular file" if stat.S_ISREG(mode) else "not a socket")
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.settimeout(self.timeout_s)
        try:
            s.connect(str(self.path))
        except FileNotFoundError:
            s.close()
            raise DaemonNotRunning(self.path, "the socket does not exist") from None
        except ConnectionRefusedError:
            s.close()
            raise DaemonNotRunning(self.path, "connection refused: a socket left by a daemon that "
                                   "is no longer running") from None
        except PermissionError:
            s.close()
            raise ClientError(f"permission denied on {self.path}: add your user to the daemon's "
                              f"group (daemon.group) or run as that user") from None
        except OSError as e:
            s.close()
            if e.errno in (errno.ENOTDIR, errno.ENOENT):
                raise DaemonNotRunning(self.path, e.strerror or "no such path") from None
            raise ClientError(f"cannot connect to {self.path}: {e.strerror}") from None
        self._sock = s
        return self

    def close(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None
                self._buf.clear()

    def __enter__(self) -> Client:
        return self.connect()

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------------ requests
    def request(self, cmd: str, args: Mapping[str, Any] | None = None,
                timeout_s: float | None = None) -> dict:
        """Send one request and return the whole reply dict (ok true or false)."""
        self.connect()
        assert self._sock is not None
        rid = next(self._ids)
        try:
            line = api.encode_request(cmd, args, rid)
        except (TypeError, ValueError) as e:  # NaN/inf or a non-JSON value: never sent
            raise ClientError(f"{cmd}: arguments are not valid JSON ({e})") from None
        try:
            self._sock.sendall(line)
        except (BrokenPipeError, ConnectionResetError) as e:
            # the daemon may have said why before it closed (too_many_clients): report that
            try:
                said = self._read_reply(0.5)
            except ProtocolError:
                said = None
            self.close()
            if said is not None and not said.get("ok", True):
                return said
            raise ProtocolError(f"connection to cdpsd lost while sending ({e})") from None
        reply = self._read_reply(timeout_s if timeout_s is not None else self.timeout_s)
        if reply.get("id") not in (rid, None):
            raise ProtocolError(f"reply id {reply.get('id')!r} does not match request {rid}")
        return reply

    def call(self, cmd: str, args: Mapping[str, Any] | None = None,
             timeout_s: float | None = None) -> Any:
        """Send one request; return ``result`` or raise CommandFailed."""
        reply = self.request(cmd, args, timeout_s)
        if not reply["ok"]:
            raise CommandFailed(cmd, reply.get("error") or {})
        return reply.get("result")

    def _read_reply(self, timeout_s: float) -> dict:
        assert self._sock is not None
        deadline = time.monotonic() + timeout_s
        while True:
            i = self._buf.find(b"\n")
            if i >= 0:
                line = bytes(self._buf[:i])
                del self._buf[:i + 1]
                try:
                    return api.decode_reply(line)
                except ValueError as e:
                    raise ProtocolError(str(e)) from None
            left = deadline - time.monotonic()
            if left <= 0:
                raise ProtocolError(f"no reply from cdpsd within {timeout_s:g} s")
            self._sock.settimeout(left)
            try:
                data = self._sock.recv(65536)
            except TimeoutError:
                raise ProtocolError(f"no reply from cdpsd within {timeout_s:g} s") from None
            except OSError as e:
                self.close()
                raise ProtocolError(f"connection to cdpsd lost ({e})") from None
            if not data:
                self.close()
                raise ProtocolError("cdpsd closed the connection (daemon stopped?)")
            self._buf += data
            if len(self._buf) > MAX_REPLY_BYTES:
                self.close()
                raise ProtocolError(f"reply longer than {MAX_REPLY_BYTES} bytes")
