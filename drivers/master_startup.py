"""Start-up of the CiA 402 master (part of drivers.cia402.Cia402Master, a mixin): NMT reset
communication, boot-up wait, SDO commissioning of every node (drivers.startup) with canopen's
SDO client fed by a python-can Notifier thread, NMT start, master heartbeat on.

The notifier is stopped before start() returns: during cyclic operation the loop thread is the
only reader of the bus (later SDO transfers: drivers.cyclic_sdo).
"""
from __future__ import annotations

import logging
import queue
import time
from collections.abc import Callable

import can

from . import pdo
from .base import DriveError
from .bus import TracedBus, drive_filters
from .canlink import check_link, read_link
from .homing_mode import probe_homing
from .identity import read_identity
from .pdo import NMT_STATE_NAMES, emcy_cob_id, heartbeat_cob_id, tpdo_cob_id
from .pdo_layout import rpdo_packer, tpdo_unpacker
from .startup import NodeResult, commission, hold_consumer

__all__ = ["MasterStartup"]

_K_TPDO, _K_EMCY, _K_HB, _K_SDO = 1, 2, 3, 4


class MasterStartup:
    """The blocking start-up of Cia402Master (mixin: uses the master's state)."""
    def start(self) -> None:
        """NMT reset comm, boot-up wait, SDO configure + verify, NMT start, heartbeat on."""
        if self._closed:
            raise DriveError("start(): the drive set is closed", step="start")
        import canopen  # start-up only

        clock = self._clock
        inbox: queue.SimpleQueue = queue.SimpleQueue()
        net = canopen.Network(self._bus)
        remotes = []
        for d in self._nodes:
            try:
                od = canopen.import_od(d.eds_path, d.node_id)
            except Exception as e:  # canopen raises assorted errors on a bad EDS
                raise DriveError(f"drive node {d.node_id} (cable {d.cable}): cannot load EDS "
                                 f"{d.eds_path!r}: {e}", d.node_id, "EDS") from None
            node = canopen.RemoteNode(d.node_id, od)
            net.add_node(node)
            node.sdo.RESPONSE_TIMEOUT = self._settings.sdo_timeout_s
            remotes.append(node)
            for cob in (heartbeat_cob_id(d.node_id), emcy_cob_id(d.node_id)):
                net.subscribe(cob, lambda cob_id, data, ts: inbox.put((clock(), cob_id, bytes(data))))
        notifier = can.Notifier(self._bus, net.listeners, 0.01)
        net.notifier = notifier
        try:
            self._startup(remotes, inbox)
        finally:
            notifier.stop()
            net.notifier = None
            for node in remotes:
                try:
                    net.unsubscribe(heartbeat_cob_id(node.id))
                    net.unsubscribe(emcy_cob_id(node.id))
                except Exception:
                    pass
        # Cyclic mode: only the cyclic SDO jobs' answers besides PDOs; narrow the kernel filter if possible.
        # (SocketCAN only: software filters on other buses would stall recv(0), see bus.py.)
        raw = self._bus.inner if isinstance(self._bus, TracedBus) else self._bus
        if type(raw).__name__ == "SocketcanBus":
            extra = [{"can_id": c, "can_mask": 0x7FF, "extended": False} for c, (k, i) in
                     self._dispatch.items() if k == _K_TPDO and c != tpdo_cob_id(self._nodes[i].node_id)]
            raw.set_filters(drive_filters([d.node_id for d in self._nodes]) + extra)   # SDO answers: cyclic jobs
        self.started = True

    def _apply_layout(self, i: int, r: NodeResult) -> None:
        """Cyclic codecs, COB-IDs and capabilities of node i as commissioned."""
        del self._dispatch[next(c for c, v in self._dispatch.items() if v == (_K_TPDO, i))]
        self._dispatch[r.tpdo.cob_id] = (_K_TPDO, i)
        self._rpdo = self._rpdo[:i] + (self._path.frame(r.rpdo.cob_id, r.rpdo.size),) + self._rpdo[i + 1:]
        self._rpdo_pack[i] = rpdo_packer(r.rpdo, self._rpdo[i][2])     # (frame, buffer, data offset)
        self._tpdo_unpack[i] = tpdo_unpacker(r.tpdo)
        self._tpdo_len[i] = r.tpdo.size
        fb = self.feedback[i]
        fb.torque_ff, fb.interpolation, fb.drive_limits = r.torque_ff, r.interpolation, r.drive_limits

    def _drain_startup(self, inbox: queue.SimpleQueue, on_hb) -> None:
        while True:
            try:
                t, cob, data = inbox.get_nowait()
            except queue.Empty:
                return
            kind_i = self._dispatch.get(cob)
            if kind_i is None:
                continue
            kind, i = kind_i
            if kind == _K_HB:
                if len(data) != 1:
                    self._garbage(t, i, f"heartbeat with {len(data)} data bytes")
                    continue
                on_hb(t, i, data[0])
            elif kind == _K_EMCY:
                self._handle_emcy(t, i, data)

    def _wait(self, inbox, on_hb, done: Callable[[], bool], deadline_s: float) -> bool:
        clock = self._clock
        while True:
            now = clock()
            self._send_heartbeat_if_due(now)
            self._drain_startup(inbox, on_hb)
            if done():
                return True
            if now > deadline_s:
                return False
            time.sleep(0.001)

    def _startup(self, remotes, inbox) -> None:
        cfg = self._settings
        clock = self._clock
        n = self._n
        booted = [False] * n
        operational = [False] * n

        def on_hb(t, i, state):
            fb = self.feedback[i]
            fb.last_heartbeat_s = t
            fb.nmt_state = NMT_STATE_NAMES.get(state, f"0x{state:02X}")
            if state == 0x00:
                booted[i] = True
            elif state == 0x05 and booted[i]:
                operational[i] = True

        # 0. the link itself: the interface's real bitrate and state
        b = self._settings.bus
        if b.interface == "socketcan":
            self._event(clock(), None, "info", check_link(read_link(b.channel), b.bitrate_bps))
        # 1. NMT reset communication, boot-up per node.
        self._drain_startup(inbox, lambda *a: None)
        t_reset = clock()
        for d in self._nodes:
            self._nmt(pdo.NMT_RESET_COMMUNICATION, d.node_id)
        self._event(t_reset, None, "info", f"NMT reset communication sent to nodes {[d.node_id for d in self._nodes]}")
        if not self._wait(inbox, on_hb, lambda: all(booted), t_reset + cfg.boot_timeout_s):
            missing = [self._who(i) for i in range(n) if not booted[i]]
            first = next(i for i in range(n) if not booted[i])
            raise DriveError(f"start-up step 'boot-up': {', '.join(missing)} sent no boot-up within "
                             f"{cfg.boot_timeout_s:g} s after NMT reset communication",
                             self._nodes[first].node_id, "boot-up")
        # 2. SDO configuration and read-back.
        def between() -> None:
            self._send_heartbeat_if_due(clock())
            self._drain_startup(inbox, on_hb)

        results = tuple(commission(node.sdo, node.object_dictionary, self._plans[i], between)
                        for i, node in enumerate(remotes))
        self.commissioning = results
        homing = []                 # CiA 402 homing mode offered? (before the consumer heartbeats are armed)
        for node in remotes:
            between()
            homing.append(probe_homing(node.sdo))
        problems = tuple(p for r in results for p in r.problems)
        if not problems:            # the consumer heartbeats last, then at once the master's
            problems = tuple(p for i, nd in enumerate(remotes)
                             for p in hold_consumer(nd.sdo, nd.object_dictionary, self._plans[i], between))
        for r in results:
            for note in r.notes:
                self._event(clock(), r.node_id, "info", note, logging.WARNING)
        if problems:
            bad = sorted({int(p.split()[2]) for p in problems})
            raise DriveError(f"start-up step 'commissioning': {len(problems)} finding(s) on node(s) "
                             f"{bad}:\n  " + "\n  ".join(problems), bad[0], "commissioning",
                             code="E_COMMISSIONING", problems=problems)
        for i, r in enumerate(results):
            self._apply_layout(i, r)
            self.feedback[i].identity = read_identity(remotes[i].sdo)
            self._ods[i] = remotes[i].object_dictionary         # for the cyclic SDO jobs (master_jobs)
            self.feedback[i].homing_mode, why = homing[i]
            self._event(clock(), r.node_id, "info", f"{self._who(i)}: homing: {why}")
            self._event(clock(), r.node_id, "info", f"{self._who(i)}: commissioned ({len(r.written)} "
                        f"written, {len(r.kept)} already held); torque feed-forward "
                        f"{'on' if r.torque_ff else 'OFF (no 0x60B2)'}; cycle from {r.interpolation}; "
                        f"drive limits {'set' if r.drive_limits else 'not set'}")
        self._force_heartbeat(clock())          # arms every drive's consumer heartbeat
        # 3. NMT start, wait for the operational heartbeat.
        t_start = clock()
        for d in self._nodes:
            self._nmt(pdo.NMT_START, d.node_id)
        if not self._wait(inbox, on_hb, lambda: all(operational), t_start + cfg.boot_timeout_s):
            missing = [self._who(i) for i in range(n) if not operational[i]]
            first = next(i for i in range(n) if not operational[i])
            raise DriveError(f"start-up step 'NMT start': {', '.join(missing)} sent no operational heartbeat "
                             f"within {cfg.boot_timeout_s:g} s after NMT start",
                             self._nodes[first].node_id, "NMT start")
        for fb in self.feedback:
            fb.heartbeat_ok = True
        # A consumer starts monitoring at the first heartbeat after its 0x1016 was written:
        # send one now so that a master dying right after start-up is still detected.
        self._force_heartbeat(clock())
        self._event(clock(), None, "info", "all drives operational; master heartbeat on")

    def _start_unconfigured(self, now_s: float) -> None:
        """Enter cyclic mode WITHOUT the start-up sequence (benchmarks and tests whose peer
        needs no configuration). Never use this with real drives."""
        for fb in self.feedback:
            fb.heartbeat_ok = True
            fb.last_heartbeat_s = now_s
            fb.nmt_state = "operational"
        self.started = True
