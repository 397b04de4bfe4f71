"""cdpsd's Unix-domain-socket server: one thread (selectors) for every client.

The server only moves bytes and applies the protocol bounds; what a request does is the
``Dispatcher``'s business (controller.daemon). Guarantees, whatever a client does:

- a request line longer than ``max_message_bytes`` is answered ``too_large`` and the
  connection closed; at most ``max_clients`` connections (the next one gets
  ``too_many_clients``); a client idle longer than ``idle_timeout_s``, or whose request line
  is not complete within ``request_timeout_s`` (a trickle), is closed;
- one request in flight per client (later lines wait in the client's socket: back-pressure),
  and token buckets (per client and for all clients together) bound the request rate, so a
  flood is slowed, not served, and the API thread's share of the interpreter stays bounded;
- replies a client does not read are buffered up to ``max_output_bytes``, then it is dropped;
- nothing here blocks: a command for the control loop is submitted to its bounded queue and
  its reply polled (every ``poll_s`` while one is pending), so the loop is never waited on;
- any exception while serving one client closes that client only (logged), never the server.
"""

from __future__ import annotations

import errno
import grp
import logging
import os
import selectors
import socket
import stat
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from controller.service import api

__all__ = ["ApiServer", "Dispatcher", "Pending", "ServerError", "prepare_socket_path"]

log = logging.getLogger(__name__)


def _peer_pid(s: socket.socket) -> str:
    """" (pid P)" of a Unix socket's peer (SO_PEERCRED), "" where unavailable."""
    try:
        import struct
        pid, _, _ = struct.unpack("3i", s.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i")))
        return f" (pid {pid})"
    except (OSError, AttributeError):
        return ""


class ServerError(RuntimeError):
    """The socket could not be set up (path in use by a running daemon, bad group, ...)."""


class Pending(Protocol):
    """A request handed to the loop: ``poll()`` returns its reply dict once answered."""

    deadline_s: float  # monotonic time after which the server answers "timeout"

    def poll(self) -> dict | None: ...


class Dispatcher(Protocol):
    """Turns a validated request into a reply dict now, or a Pending answered later."""

    schema: dict

    def handle(self, request: api.Request) -> dict | Pending: ...


@dataclass
class _Client:
    sock: socket.socket
    fd: int
    inbuf: bytearray = field(default_factory=bytearray)
    outbuf: bytearray = field(default_factory=bytearray)
    pending: Any = None
    pending_id: Any = None
    closing: bool = False          # close once outbuf is flushed
    last_activity_s: float = 0.0
    partial_since_s: float | None = None   # when the unfinished request line started
    tokens: float = 0.0
    tokens_t: float = 0.0
    events: int = 0
    name: str = ""                 # "client N (pid P)": the owner of its moves
    served: int = 0                # requests answered or handed to the loop


def prepare_socket_path(path: Path, gid: int = -1) -> None:
    """Make the parent directory (0750, group ``gid``, if created) and remove a stale socket.
    Raises ServerError if a daemon answers on ``path`` or ``path`` is not a socket."""
    if not path.parent.is_dir():
        try:
            path.parent.mkdir(mode=0o750, parents=True, exist_ok=True)
            if gid != -1:
                os.chown(path.parent, -1, gid)
        except OSError as e:
            raise ServerError(f"cannot create the socket directory {path.parent}: {e.strerror}") from None
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if not stat.S_ISSOCK(st.st_mode):
        raise ServerError(f"{path} exists and is not a socket; refusing to replace it")
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    probe.settimeout(0.5)
    try:
        probe.connect(str(path))
    except OSError as e:
        if e.errno not in (errno.ECONNREFUSED, errno.ENOENT):
            raise ServerError(f"{path}: cannot check the existing socket ({e.strerror})") from None
        path.unlink()  # stale: nobody listening
        log.info("removed stale socket %s", path)
        return
    finally:
        probe.close()
    raise ServerError(f"another cdpsd is already listening on {path}")


class ApiServer:
    """Serves newline-delimited JSON on a Unix socket on its own thread ("cdps-api")."""

    def __init__(self, path: str | os.PathLike, dispatcher: Dispatcher, *, max_clients: int = 8,
                 max_message_bytes: int = api.MAX_MESSAGE_BYTES, group: str | None = None,
                 mode: int = 0o660, max_output_bytes: int = 1024 * 1024,
                 idle_timeout_s: float = 300.0, rate_per_s: float = 500.0, burst: float = 100.0,
                 total_rate_per_s: float = 1500.0, request_timeout_s: float = 10.0,
                 rt_priority: int = 0,
                 poll_s: float = 0.001, clock: Callable[[], float] = time.monotonic):
        self.path = Path(path)
        self.dispatcher = dispatcher
        self.max_clients = max_clients
        self.max_message_bytes = max_message_bytes
        self.group, self.mode = group, mode
        self.max_output_bytes = max_output_bytes
        self.idle_timeout_s = idle_timeout_s
        self.request_timeout_s = request_timeout_s
        self.rt_priority = rt_priority
        self.rt_text = "SCHED_OTHER"
        self.rate_per_s, self.burst = rate_per_s, burst
        # all clients together: bounds the API thread's share of the interpreter (GIL)
        self.total_rate_per_s = total_rate_per_s
        self._gtokens, self._gtokens_t = burst, clock()
        self.poll_s = poll_s
        self._clock = clock
        self._sel = selectors.DefaultSelector()
        self._clients: dict[int, _Client] = {}
        self._listener: socket.socket | None = None
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.stats = {"accepted": 0, "refused_clients": 0, "requests": 0, "errors": 0,
                      "too_large": 0, "dropped_slow": 0, "client_exceptions": 0, "timeouts": 0}

    # ------------------------------------------------------------------ lifecycle
    def bind(self) -> None:
        """Create the listening socket (mode, group) without serving yet."""
        gid = -1
        if self.group:
            try:
                gid = grp.getgrnam(self.group).gr_gid
            except KeyError:
                raise ServerError(f"daemon.group {self.group!r}: no such group") from None
        prepare_socket_path(self.path, gid)
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old = os.umask(0o177)  # the socket is born 0600, then opened up to self.mode
        try:
            s.bind(str(self.path))
        except OSError as e:
            s.close()
            raise ServerError(f"cannot bind {self.path}: {e.strerror}") from None
        finally:
            os.umask(old)
        try:
            if gid != -1:
                os.chown(self.path, -1, gid)
            os.chmod(self.path, self.mode)
        except OSError as e:
            s.close()
            raise ServerError(f"cannot set owner/mode of {self.path}: {e.strerror}") from None
        s.listen(max(8, self.max_clients))
        s.setblocking(False)
        self._listener = s
        self._sel.register(s, selectors.EVENT_READ, "listen")
        self._sel.register(self._wake_r, selectors.EVENT_READ, "wake")

    def start(self) -> None:
        if self._listener is None:
            self.bind()
        self._thread = threading.Thread(target=self._run, name="cdps-api", daemon=True)
        self._thread.start()

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop serving, close every client and remove the socket file."""
        self._stop.set()
        try:
            os.write(self._wake_w, b"x")
        except OSError:
            pass
        if self._thread is not None:
            self._thread.join(timeout_s)
        for c in list(self._clients.values()):
            self._drop(c, "server closing")
        if self._listener is not None:
            try:
                self._sel.unregister(self._listener)
            except (KeyError, ValueError):
                pass
            self._listener.close()
            self._listener = None
            try:
                if stat.S_ISSOCK(os.lstat(self.path).st_mode):
                    self.path.unlink()
            except OSError:
                pass
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass
        self._wake_r = self._wake_w = -1

    @property
    def client_count(self) -> int:
        return len(self._clients)

    # ------------------------------------------------------------------ the thread
    def _run(self) -> None:
        if self.rt_priority:
            self._apply_rt()
        while not self._stop.is_set():
            try:
                self._iterate()
            except Exception:  # pragma: no cover - a bug here must not kill the API
                log.exception("API server iteration failed; continuing")
                time.sleep(0.01)

    def _apply_rt(self) -> None:
        """SCHED_FIFO at ``rt_priority`` (below the loop's) when permitted: while this thread
        holds the interpreter lock it must not be preempted by ordinary processes, or the loop
        would wait for the lock (priority inversion). Its work is bounded by the rate buckets."""
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
            self.rt_text = f"SCHED_FIFO {self.rt_priority}"
        except (PermissionError, OSError, AttributeError) as e:
            self.rt_text = f"not permitted ({e})"
        log.info("API thread scheduling: %s", self.rt_text)

    def _iterate(self) -> None:
        now = self._clock()
        timeout = 1.0
        if self._clients:
            timeout = min(timeout, max(self.poll_s, min(self.request_timeout_s, self.idle_timeout_s) / 4))
        for c in self._clients.values():
            if c.pending is not None:
                timeout = min(timeout, self.poll_s)
            elif not c.closing and b"\n" in c.inbuf:  # a line waits: now, or when a token is due
                timeout = min(timeout, 0.0 if c.tokens >= 1.0 and self._gtokens >= 1.0 else
                              max(self.poll_s, (1.0 - c.tokens) / self.rate_per_s,
                                  (1.0 - self._gtokens) / self.total_rate_per_s))
        for key, events in self._sel.select(timeout):
            if key.data == "listen":
                self._accept()
            elif key.data == "wake":
                try:
                    os.read(self._wake_r, 4096)
                except OSError:
                    pass
            else:
                c = self._clients.get(key.fd)
                if c is None:
                    continue
                try:
                    if events & selectors.EVENT_WRITE:
                        self._flush(c)
                    if events & selectors.EVENT_READ and c.fd in self._clients:
                        self._read(c)
                except Exception as e:
                    self.stats["client_exceptions"] += 1
                    log.warning("client fd %d: %s; dropping it", c.fd, e)
                    self._drop(c, "exception")
        now = self._clock()
        for c in list(self._clients.values()):
            try:
                self._service(c, now)
            except Exception as e:
                self.stats["client_exceptions"] += 1
                log.warning("client fd %d: %s; dropping it", c.fd, e, exc_info=True)
                self._drop(c, "exception")

    def _accept(self) -> None:
        assert self._listener is not None
        for _ in range(64):
            try:
                s, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as e:  # e.g. EMFILE: keep serving the others
                log.warning("accept failed: %s", e)
                return
            s.setblocking(False)
            if len(self._clients) >= self.max_clients:
                # stop, disable and status must always get through: the oldest idle client
                # (nothing pending, nothing to send) makes room for the new one
                idle = [c for c in self._clients.values() if c.pending is None and not c.outbuf and not c.inbuf]
                if idle:
                    # a connection that never sent a request first, the newest of those (a flood
                    # of idle connections replaces itself, not the clients before it); else the
                    # longest idle
                    old = min(idle, key=lambda c: (1, c.last_activity_s) if c.served else (0, -c.last_activity_s))
                    self.stats["evicted"] = self.stats.get("evicted", 0) + 1
                    try:
                        old.sock.send(api.encode_reply(api.error_reply(
                            None, "too_many_clients", f"closed to make room for a new client: cdpsd serves at "
                            f"most {self.max_clients} clients (daemon.max_clients) and this one was the "
                            f"longest idle")))
                    except OSError:
                        pass
                    self._drop(old, "evicted (oldest idle, max_clients reached)")
            if len(self._clients) >= self.max_clients:
                self.stats["refused_clients"] += 1
                try:
                    s.send(api.encode_reply(api.error_reply(
                        None, "too_many_clients",
                        f"cdpsd serves at most {self.max_clients} clients (daemon.max_clients); try again later")))
                except OSError:
                    pass
                s.close()
                continue
            now = self._clock()
            c = _Client(s, s.fileno(), last_activity_s=now, tokens=self.burst, tokens_t=now)
            self._seq = getattr(self, "_seq", 0) + 1
            c.name = f"client {self._seq}{_peer_pid(s)}"
            self._clients[c.fd] = c
            self.stats["accepted"] += 1
            self._set_events(c)

    def _set_events(self, c: _Client) -> None:
        ev = 0
        # read only when nothing is in flight and no complete line waits (back-pressure)
        if not c.closing and c.pending is None and b"\n" not in c.inbuf:
            ev |= selectors.EVENT_READ
        if c.outbuf:
            ev |= selectors.EVENT_WRITE
        if ev == c.events:
            return
        if c.events == 0:
            self._sel.register(c.sock, ev)
        elif ev == 0:
            self._sel.unregister(c.sock)
        else:
            self._sel.modify(c.sock, ev)
        c.events = ev

    def _read(self, c: _Client) -> None:
        try:
            data = c.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(c, "recv error")
            return
        if not data:
            self._drop(c, "client closed")
            return
        c.last_activity_s = self._clock()
        if c.partial_since_s is None:
            c.partial_since_s = c.last_activity_s
        c.inbuf += data
        if b"\n" not in c.inbuf and len(c.inbuf) > self.max_message_bytes:
            self._too_large(c, len(c.inbuf))

    def _too_large(self, c: _Client, n: int) -> None:
        self.stats["too_large"] += 1
        c.inbuf.clear()
        self._send(c, api.error_reply(
            None, "too_large", f"request line of more than {n} bytes exceeds the limit of "
            f"{self.max_message_bytes} bytes (daemon.max_message); closing the connection"))
        c.closing = True

    def _service(self, c: _Client, now: float) -> None:
        if c.fd not in self._clients:
            return
        if c.pending is not None:
            reply = None
            try:
                reply = c.pending.poll()
            except Exception as e:
                log.exception("command failed in dispatch")
                reply = api.error_reply(c.pending_id, "internal", f"internal error: {e}")
            if reply is None and now > c.pending.deadline_s:
                abandon = getattr(c.pending, "abandon", None)
                if abandon is None or abandon():
                    self.stats["timeouts"] += 1
                    reply = api.error_reply(c.pending_id, "timeout",
                                            "the controller did not answer in time: the command was "
                                            "abandoned (a move not yet started will not start); "
                                            "check `cdpsctl status`")
                else:  # the loop answered in the meantime: report its answer
                    reply = c.pending.poll()
            if reply is not None:
                c.pending = None
                self._send(c, reply)
        if c.pending is None and not c.closing:
            # token bucket: one request per token
            c.tokens = min(self.burst, c.tokens + (now - c.tokens_t) * self.rate_per_s)
            c.tokens_t = now
            self._gtokens = min(self.burst, self._gtokens + (now - self._gtokens_t) * self.total_rate_per_s)
            self._gtokens_t = now
            if c.tokens >= 1.0 and self._gtokens >= 1.0:
                i = c.inbuf.find(b"\n")
                if i >= 0:
                    line = bytes(c.inbuf[:i])
                    del c.inbuf[:i + 1]
                    c.partial_since_s = now if c.inbuf else None
                    c.tokens -= 1.0
                    self._gtokens -= 1.0
                    c.last_activity_s = now
                    self._handle_line(c, line)
                    if b"\n" not in c.inbuf and len(c.inbuf) > self.max_message_bytes:
                        self._too_large(c, len(c.inbuf))
        if c.fd not in self._clients:
            return
        if not c.inbuf:
            c.partial_since_s = None
        elif (c.pending is None and b"\n" not in c.inbuf and c.partial_since_s is not None and not c.closing
              and now - c.partial_since_s > self.request_timeout_s):
            c.inbuf.clear()  # a request trickling in (slowloris) holds a client slot: refuse it
            self._send(c, api.error_reply(None, "timeout", f"request line not completed within "
                                          f"{self.request_timeout_s:g} s; closing the connection"))
            c.closing = True
        if c.pending is None and not c.outbuf and now - c.last_activity_s > self.idle_timeout_s:
            self._drop(c, "idle")
            return
        if c.fd in self._clients:
            if c.closing and not c.outbuf:
                self._drop(c, "closed after error")
                return
            self._set_events(c)

    def _handle_line(self, c: _Client, line: bytes) -> None:
        self.stats["requests"] += 1
        c.served += 1
        if line.endswith(b"\r"):
            line = line[:-1]
        try:
            req = api.parse_request(line, self.dispatcher.schema, self.max_message_bytes)
        except api.RequestError as e:
            self.stats["errors"] += 1
            self._send(c, api.error_reply(e.request_id, e.code, e.message, e.field, **e.details))
            if e.code == "too_large":
                c.closing = True
            return
        if req.cmd == "move":      # the move's owner (controller: ownership of moves in flight)
            req = api.Request(req.id, req.cmd, {**req.args, "client": c.name})
        try:
            out = self.dispatcher.handle(req)
        except api.RequestError as e:
            self.stats["errors"] += 1
            self._send(c, api.error_reply(req.id, e.code, e.message, e.field, **e.details))
            return
        except Exception as e:
            log.exception("dispatch of %s failed", req.cmd)
            self._send(c, api.error_reply(req.id, "internal", f"internal error in {req.cmd}: {e}"))
            return
        if isinstance(out, (dict, bytes, bytearray)):
            self._send(c, out)
        else:
            c.pending, c.pending_id = out, req.id

    def _send(self, c: _Client, reply: dict | bytes) -> None:
        if isinstance(reply, (bytes, bytearray)):  # pre-encoded by the dispatcher
            c.outbuf += reply
            self._flush(c)
            return
        try:
            data = api.encode_reply(reply)
        except (TypeError, ValueError) as e:
            log.exception("unencodable reply")
            data = api.encode_reply(api.error_reply(reply.get("id"), "internal", f"unencodable reply: {e}"))
        c.outbuf += data
        self._flush(c)

    def _flush(self, c: _Client) -> None:
        while c.outbuf:
            try:
                n = c.sock.send(c.outbuf)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._drop(c, "send error")
                return
            del c.outbuf[:n]
        if len(c.outbuf) > self.max_output_bytes:
            self.stats["dropped_slow"] += 1
            self._drop(c, "not reading its replies")
            return
        if c.fd in self._clients:
            self._set_events(c)

    def _drop(self, c: _Client, why: str) -> None:
        if self._clients.pop(c.fd, None) is None:
            return
        log.debug("client fd %d dropped: %s", c.fd, why)
        if c.events:
            try:
                self._sel.unregister(c.sock)
            except (KeyError, ValueError):
                pass
        try:
            c.sock.close()
        except OSError:
            pass
