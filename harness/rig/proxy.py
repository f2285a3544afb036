"""A fault-injecting relay between a rig's two sides, for trying the fail-safe: `python -m hosmc.rig.proxy`.

It stands where the controller believes the bench is (and the bench the controller), relays both ways, and on
the measurement frames injects what a real link does: loss, duplicates, reordering, a burst held back, a field
turned to NaN, a cut frame, a bench that goes quiet. Faults follow a seeded plan, one fault per frame, none in
the first `clean_first` frames or inside the burst and the silence, so that every injected fault has exactly
one signature at the controller. Every control frame is checked on the way: finite, inside its field's range.
The log (JSON, at the end) lists each fault with the sequence numbers it hit.
"""
from __future__ import annotations

import argparse
import json
import math
import random
import select
import signal
import socket
import struct
import sys
import time
from pathlib import Path

from hosmc.rig.config import _split, load_rig
from hosmc.rig.frames import TYPES

FAULTS = ("drop", "duplicate", "reorder", "nan", "truncate")


class Relay:
    def __init__(self, rig_path: str, controller: str, bench: str, listen_controller: str, listen_bench: str,
                 plan: dict):
        rig = load_rig(rig_path)
        self.measurement, self.control = rig.measurement, rig.control
        self.to_controller = self._socket(_split(listen_controller), _split(controller))
        self.to_bench = self._socket(_split(listen_bench), _split(bench))
        self.plan = plan
        self.random = random.Random(plan.get("seed", 0))
        self.log: dict = {f: [] for f in FAULTS} | {"delayed": [], "silenced": [], "forwarded": 0,
                                                    "control": {"frames": 0, "non_finite": 0, "out_of_range": 0}}
        self.held: list[tuple[float, bytes]] = []  # (release time, frame), in order
        self.reordered: bytes | None = None
        self.delay_until = self.silence_until = None

    @staticmethod
    def _socket(local, remote) -> socket.socket:
        s = socket.socket(socket.AF_INET6 if ":" in local[0] else socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(local)
        s.connect(remote)
        s.setblocking(False)
        return s

    @staticmethod
    def _send(s: socket.socket, data: bytes) -> None:
        try:
            s.send(data)
        except (ConnectionRefusedError, BlockingIOError):
            pass

    def _sequence(self, data: bytes) -> int:
        f = self.measurement.sequence
        order = "<" if self.measurement.byte_order == "little" else ">"
        return struct.unpack_from(order + TYPES[f.type][0], data, f.offset)[0]

    def measurement_frame(self, data: bytes, now: float) -> None:
        if len(data) != self.measurement.size:
            self._send(self.to_controller, data)
            return
        seq = self._sequence(data)
        plan = self.plan
        silence, delay = plan.get("silence"), plan.get("delay")
        if silence and self.silence_until is None and seq >= silence["at_seq"]:
            self.silence_until = now + silence["for_s"]
        if self.silence_until is not None and now < self.silence_until:
            self.log["silenced"].append(seq)
            return
        if delay and self.delay_until is None and seq >= delay["at_seq"]:
            self.delay_until = now + delay["hold_s"]
        if self.delay_until is not None and now < self.delay_until:
            self.log["delayed"].append(seq)
            self.held.append((self.delay_until, data))
            return
        self.release(now)
        if self.reordered is not None:  # the frame after a held one goes clean, then the held one
            self._forward(data)
            self._forward(self.reordered)
            self.reordered = None
            return
        fault = None
        if seq >= plan.get("clean_first", 200):
            draw = self.random.random()
            for name in FAULTS:
                draw -= plan.get(name, 0.0)
                if draw < 0:
                    fault = name
                    break
        if fault is not None:
            self.log[fault].append(seq)
        if fault == "drop":
            return
        if fault == "reorder":
            self.reordered = data
            return
        if fault == "truncate":
            data = data[:-1]
        if fault == "nan":
            f = self.measurement.values[0]
            order = "<" if self.measurement.byte_order == "little" else ">"
            buffer = bytearray(data)
            struct.pack_into(order + TYPES[f.type][0], buffer, f.offset, math.nan)
            data = bytes(buffer)
        self._forward(data)
        if fault == "duplicate":
            self._forward(data)

    def _forward(self, data: bytes) -> None:
        self.log["forwarded"] += 1
        self._send(self.to_controller, data)

    def release(self, now: float) -> None:
        while self.held and self.held[0][0] <= now:
            self._forward(self.held.pop(0)[1])

    def control_frame(self, data: bytes) -> None:
        checks = self.log["control"]
        checks["frames"] += 1
        frame = self.control.unpack(data)
        if frame is not None:
            if not frame[4]:
                checks["non_finite"] += 1
            elif any(not f.low <= v <= f.high for f, v in zip(self.control.values, frame[3])):
                checks["out_of_range"] += 1
        self._send(self.to_bench, data)

    def run(self, duration_s: float, log: Path) -> None:
        ended = []
        signal.signal(signal.SIGTERM, lambda *a: ended.append(1))
        end = time.monotonic() + duration_s
        try:
            while not ended and time.monotonic() < end:
                ready, _, _ = select.select([self.to_bench, self.to_controller], [], [], 0.001)
                now = time.monotonic()
                for s in ready:
                    while True:
                        try:
                            data = s.recv(65536)
                        except (BlockingIOError, ConnectionRefusedError):
                            break
                        if s is self.to_bench:
                            self.measurement_frame(data, now)
                        else:
                            self.control_frame(data)
                self.release(now)
        finally:
            Path(log).write_text(json.dumps(self.log))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hosmc.rig.proxy", description=__doc__.splitlines()[0])
    p.add_argument("rig", help="the rig file (for the frames' layouts)")
    p.add_argument("--controller", required=True, help="the controller's address, HOST:PORT")
    p.add_argument("--bench", required=True, help="the bench's address, HOST:PORT")
    p.add_argument("--listen-controller", required=True, help="where the controller sends (its rig file's bench)")
    p.add_argument("--listen-bench", required=True, help="where the bench sends (its rig file's controller)")
    p.add_argument("--plan", default="{}", help="the faults, JSON: drop, duplicate, reorder, nan, truncate "
                   "(probabilities), delay {at_seq, hold_s}, silence {at_seq, for_s}, seed, clean_first")
    p.add_argument("--duration", type=float, default=60.0, help="seconds to relay (default 60; SIGTERM ends it)")
    p.add_argument("--log", required=True, help="where the JSON log of the faults goes")
    args = p.parse_args(argv)
    relay = Relay(args.rig, args.controller, args.bench, args.listen_controller, args.listen_bench,
                  json.loads(args.plan))
    print("relaying", file=sys.stderr, flush=True)
    relay.run(args.duration, Path(args.log))
    return 0


if __name__ == "__main__":
    sys.exit(main())
