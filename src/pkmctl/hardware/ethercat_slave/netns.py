"""A private network namespace holding a virtual Ethernet pair: the wire between an EtherCAT master and
the virtual drives on one host.

What it runs, as root (``ip`` of iproute2)::

    ip netns add NAME
    ip -n NAME link add vA type veth peer name vB
    ip -n NAME link set lo up; ip -n NAME link set vA up; ip -n NAME link set vB up

then the drives on ``vB`` and the master on ``vA``, each through ``ip netns exec NAME …``
(:meth:`VirtualLink.command`), or this process itself inside it (:meth:`VirtualLink.entered`), and
``ip netns del NAME`` at the end (the pair goes with it). A namespace keeps the link and its raw
frames off the host's own interfaces.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import shutil
import subprocess
import uuid
from contextlib import contextmanager

from pkmctl.hardware.interface import HardwareError

__all__ = ["MASTER_IFACE", "SLAVE_IFACE", "VirtualLink", "unavailable"]

MASTER_IFACE, SLAVE_IFACE = "vA", "vB"
"""The ends of the pair: the master's and the drives'."""

CLONE_NEWNET = 0x40000000


def unavailable() -> str | None:
    """Why a virtual link cannot be made here (None: it can): not root, no ``ip``, or the kernel refuses
    network namespaces or veth pairs (tried once)."""
    if os.name != "posix" or not hasattr(os, "geteuid"):
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "a network namespace and raw EtherCAT sockets need root"
    if shutil.which("ip") is None:
        return "the ip command (iproute2) is not installed"
    try:
        with VirtualLink():
            pass
    except HardwareError as err:
        return str(err)
    return None


class VirtualLink:
    """A network namespace with a veth pair ``vA`` ↔ ``vB`` (module docstring), removed on exit.

    Parameters
    ----------
    name : str, optional
        The namespace's name (default ``pkmctl-<pid>-<random>``).
    """

    def __init__(self, name: str | None = None):
        self.name = name or f"pkmctl-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self.master, self.slave = MASTER_IFACE, SLAVE_IFACE
        self._made = False

    def _ip(self, *args: str) -> None:
        try:
            res = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20)
        except (OSError, subprocess.TimeoutExpired) as err:
            raise HardwareError(f"ip {' '.join(args)} failed: {err}") from None
        if res.returncode != 0:
            raise HardwareError(f"ip {' '.join(args)} failed: {res.stderr.strip() or res.returncode}")

    def __enter__(self) -> VirtualLink:
        self._ip("netns", "add", self.name)
        self._made = True
        try:
            self._ip("-n", self.name, "link", "add", self.master, "type", "veth", "peer", "name", self.slave)
            for iface in ("lo", self.master, self.slave):
                self._ip("-n", self.name, "link", "set", iface, "up")
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc) -> None:
        if self._made:
            self._made = False
            try:
                self._ip("netns", "del", self.name)
            except HardwareError:
                pass

    def command(self, *argv: str) -> list[str]:
        """``argv`` run inside the namespace (``ip netns exec NAME …``).

        Parameters
        ----------
        *argv : str
            The command and its arguments.
        """
        return ["ip", "netns", "exec", self.name, *argv]

    @contextmanager
    def entered(self):
        """This thread inside the namespace for the ``with`` block: the sockets it opens (a pysoem
        master's) and the processes it starts are in it; back to its own namespace afterwards."""
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        own = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
        try:
            target = os.open(f"/run/netns/{self.name}", os.O_RDONLY)
            try:
                if libc.setns(target, CLONE_NEWNET) != 0:
                    raise HardwareError(f"cannot enter the network namespace {self.name}: "
                                        f"{os.strerror(ctypes.get_errno())}")
            finally:
                os.close(target)
            try:
                yield self
            finally:
                libc.setns(own, CLONE_NEWNET)
        finally:
            os.close(own)
