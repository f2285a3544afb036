"""The rig's UDP link: a socket bound to this side's address and connected to the other side's (so that it
receives from that peer only, and learns when nothing listens there), never blocking the loop."""
from __future__ import annotations

import errno
import select
import socket
import sys

from hosmc.errors import ScenarioError


class Link:
    def __init__(self, local: tuple[str, int], remote: tuple[str, int], file: str, local_key: str, label: str):
        family = socket.AF_INET6 if ":" in local[0] else socket.AF_INET
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        self.remote, self.label = remote, label
        try:
            self.sock.bind(local)
        except OSError as err:
            self.sock.close()
            why = "is in use (another rig, or a run that has not ended?)" if err.errno == errno.EADDRINUSE \
                else f"cannot be bound: {err.strerror}"
            raise ScenarioError(file, local_key, f"{local[0]}:{local[1]} {why}") from None
        self.sock.connect(remote)
        self.sock.setblocking(False)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.refused = 0  # datagrams the peer's host refused (nothing listening there)

    def _refused(self) -> None:
        if self.refused == 0:
            print(f"note: {self.remote[0]}:{self.remote[1]} ({self.label}) refuses datagrams: nothing listens there "
                  "yet; still sending", file=sys.stderr)
        self.refused += 1

    def drain(self) -> list[bytes]:
        """Every datagram waiting, oldest first."""
        frames = []
        while True:
            try:
                frames.append(self.sock.recv(65536))
            except BlockingIOError:
                return frames
            except ConnectionRefusedError:
                self._refused()

    def wait(self, timeout_s: float) -> bytes | None:
        """The next datagram, waiting at most timeout_s (None: none came)."""
        while True:
            ready, _, _ = select.select([self.sock], [], [], timeout_s)
            if not ready:
                return None
            try:
                return self.sock.recv(65536)
            except BlockingIOError:
                continue
            except ConnectionRefusedError:
                self._refused()

    def send(self, data: bytes) -> None:
        try:
            self.sock.send(data)
        except ConnectionRefusedError:
            self._refused()
        except BlockingIOError:  # the kernel's buffer is full: this frame is dropped, as a wire would
            pass

    def close(self) -> None:
        self.sock.close()
