"""The live stream: a loop's telemetry ring served on the Foxglove WebSocket protocol, by another process.

The loop writes one record per period into a shared-memory ring (:mod:`pkmctl.telemetry.ring`) and
does nothing else for the stream. This module's server process (``python -m pkmctl.telemetry.live``,
started by :class:`LiveStream`) binds the WebSocket port, attaches the ring when the loop creates it,
reads it every few milliseconds, keeps one record in ``d`` (``d = round(1 / (rate · T_s))``: the
records whose period is a multiple of ``d``, so 200 Hz of a 2 kHz loop is every tenth) and publishes
them with ``foxglove-sdk``. The channels, schemas and fields are those of the run's MCAP log
(:func:`pkmctl.telemetry.channels.plan`: ROS 2 CDR with ``ros2msg`` schemas, which Foxglove and
PlotJuggler's Foxglove bridge both plot), stamped as in the log (the period's time from the start of
the run, ns), plus ``/live/ring``: the ring's counters (records published and dropped by the loop,
read by the server).

Nothing here can slow the loop: a server that falls behind, or is not scheduled, lets the ring fill,
and the loop then drops its records and counts them (the counts are in the run's timing and its
exit line); a viewer that is slow is the SDK's business (it drops the oldest messages of that
viewer's queue), and one that stops reading altogether neither holds the other viewers back nor
keeps the server from ending (:func:`_stop`). Nothing is buffered for a viewer that is not
connected. The server runs on the normal scheduler whatever its parent's (:func:`_normal_scheduling`).

The server binds 127.0.0.1 unless another host is given: the stream has no authentication and no
encryption, and whoever reaches the port sees the robot's every signal.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import os
import secrets
import signal
import subprocess
import sys
import time

import numpy as np

from pkmctl.errors import PkmctlError
from pkmctl.telemetry import ring as ringbuf

__all__ = ["LiveError", "LiveStream", "parse_address", "decimation", "DEFAULT_RATE", "DEFAULT_PORT", "serve"]

DEFAULT_PORT = 8765
"""Foxglove's default connection string is ``ws://localhost:8765``."""
DEFAULT_RATE = 200.0
"""Hz of the stream: enough to see a motion, a tenth of the loop's 2 kHz."""
POLL_S = 0.005
"""How often the server reads the ring, s (about ten records per read at 2 kHz)."""
BACKLOG = 1 << 14
"""Messages queued for each viewer (the SDK drops the oldest beyond): a few seconds of the stream, for
a viewer that is not scheduled for a while (the SDK's default, 1024, is a third of a second)."""
FLUSH_S = 0.5
"""How long the server stays up after the last record, s: the SDK sends the viewers' queues meanwhile."""
STOP_TIMEOUT_S = 1.0
"""How long the server process waits for the SDK's server to stop, s. Its ``stop`` waits for every
viewer's connection to close, which a viewer that does not read (a stopped process, a full socket)
never lets happen (foxglove-sdk 0.30): the process then exits without it."""
START_TIMEOUT_S = 60.0
"""How long the server process may take to bind its port (it imports NumPy, Numba and the SDK)."""
ATTACH_TIMEOUT_S = 10.0
"""How long the loop waits, before the drives are enabled, for the server to attach its ring."""
INSTALL_HINT = "pip install 'pkmctl[telemetry]'"


class LiveError(PkmctlError):
    """A live stream that cannot be served: a bad address, a port in use, the SDK missing."""


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` as ``(host, port)``; the host defaults to 127.0.0.1, port 0 picks a free port.

    Parameters
    ----------
    text : str
        The address.

    Raises
    ------
    LiveError
        If it is not an IP address (or ``localhost``) and a port from 0 to 65535.
    """
    host, sep, port = str(text).rpartition(":")
    host = host.strip("[]") if sep else "127.0.0.1"
    if host == "localhost":
        host = "127.0.0.1"
    try:
        ipaddress.ip_address(host)
        number = int(port)
    except ValueError:
        number = -1
    if not 0 <= number <= 65535:
        raise LiveError(f"--live expects [HOST:]PORT (an IP address, a port from 0 to 65535), got {text!r}")
    return host, number


def decimation(rate: float, Ts: float) -> int:
    """Periods per published record: ``max(1, round(1 / (rate · Ts)))``.

    Parameters
    ----------
    rate : float
        The stream's rate, Hz.
    Ts : float
        The loop's period, s.
    """
    return max(1, round(1.0 / (rate * Ts)))


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (only this machine can connect).

    Parameters
    ----------
    host : str
        An IP address.
    """
    return ipaddress.ip_address(host).is_loopback


class LiveStream:
    """The server process of a live stream, and the ring the loop writes into.

    ``with LiveStream(address, rate) as live:`` starts the server (refused in one line if it cannot
    bind), ``live.open`` creates the ring once the loop knows its record (and waits for the server to
    attach it), leaving the block removes the ring and stops the server after it has read what is left.

    Parameters
    ----------
    address : str
        ``[HOST:]PORT`` (:func:`parse_address`).
    rate : float
        Published records per second, Hz.
    warn : callable, optional
        ``warn(text)`` for what the user should know (an exposed port, a server that did not attach).
    capacity : int
        Records of the ring (a power of two).
    """

    def __init__(self, address: str, rate: float = DEFAULT_RATE, warn=None,
                 capacity: int = ringbuf.DEFAULT_CAPACITY) -> None:
        if not (isinstance(rate, (int, float)) and np.isfinite(rate) and rate > 0):
            raise LiveError(f"--live-rate must be a rate > 0 in Hz, got {rate!r}")
        self.host, self.port = parse_address(address)
        self.rate, self.capacity = float(rate), capacity
        self.warn = warn or (lambda text: None)
        self.name = f"pkmctl-live-{os.getpid()}-{secrets.token_hex(4)}"
        self.ring: ringbuf.Ring | None = None
        self.stats: dict | None = None
        self._process: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        """The stream's WebSocket URL."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def __enter__(self) -> LiveStream:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        """Start the server process and wait until it listens.

        Raises
        ------
        LiveError
            If the SDK is missing or the address cannot be bound (the port in use, a host not this
            machine's).
        """
        require_sdk()
        cmd = [sys.executable, "-m", "pkmctl.telemetry.live", "--ring", self.name, "--host", self.host,
               "--port", str(self.port), "--rate", repr(self.rate)]
        self._process = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                         stderr=subprocess.DEVNULL, text=True, start_new_session=True)
        line = self._process.stdout.readline().strip()
        what, _, rest = line.partition(" ")
        if what != "listening":
            self._process.wait(timeout=START_TIMEOUT_S)
            self._process = None
            reason = rest if what == "error" else f"the server process ended ({line or 'no output'})"
            raise LiveError(f"--live {self.host}:{self.port}: cannot serve the live stream: {reason}")
        self.port = int(rest.rpartition(":")[2])
        if not is_loopback(self.host):
            self.warn(f"the live stream is served on {self.url} to anyone who can reach this port: no "
                      "authentication, no encryption")

    def open(self, record_words: int, description: dict, layout=()) -> ringbuf.Ring:
        """Create the ring the loop writes into and wait (at most :data:`ATTACH_TIMEOUT_S`) for the
        server to attach it; before the loop starts, so the loop itself never waits.

        Parameters
        ----------
        record_words : int
            Words of a record, its sequence number included.
        description : dict
            The record's description (``kind``, ``Ts``, ``signals``, ``meta``; see :func:`serve`).
        layout : tuple of int
            The ring's layout words (:data:`pkmctl.telemetry.ring.W_LAYOUT`).
        """
        description = {**description, "rate": self.rate}
        self.ring = ringbuf.Ring.create(record_words, description, self.capacity, layout, name=self.name)
        deadline = time.monotonic() + ATTACH_TIMEOUT_S
        while self.ring.reader == 0 and time.monotonic() < deadline and self._process.poll() is None:
            time.sleep(0.01)
        if self.ring.reader == 0:
            self.warn("the live stream's server did not attach the telemetry ring: the loop runs, its "
                      "records are dropped and counted")
        return self.ring

    def close(self) -> dict | None:
        """Stop the server (it reads what is left in the ring first), remove the ring; the server's
        counters (:attr:`stats`): records read, published, sequence gaps, messages sent, and whether the
        SDK's server stopped in time (:func:`_stop`)."""
        process, self._process = self._process, None
        if process is not None:
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
            try:
                out, _ = process.communicate(timeout=10.0)
            except subprocess.TimeoutExpired:
                process.kill()
                out, _ = process.communicate()
            for line in out.splitlines():
                if line.startswith("stats "):
                    self.stats = json.loads(line[6:])
        if self.ring is not None:
            self.ring.close()
            self.ring = None
        return self.stats


def play(run, stream: LiveStream, stop=None) -> dict:
    """A simulated run played into the live stream at real time, for a demonstration: one record per
    sample (every numeric signal of the run, as its MCAP log has them), each pushed by one compiled
    call at its sample's time on the clock (:class:`~pkmctl.clock.Pacer`); the ring's counts.

    The simulation itself runs first, as fast as it can (a fraction of a second): what is paced is
    its playback, so the stream shows exactly the run that is saved.

    Parameters
    ----------
    run : Run
        The simulation.
    stream : LiveStream
        The stream, its server listening.
    stop : callable, optional
        ``stop()`` true ends the playback early (a Ctrl-C).
    """
    from pkmctl.clock import Pacer, now_ns

    signals = {k: np.asarray(v) for k, v in run.signals.items() if k != "t"}
    signals = {k: v for k, v in signals.items() if v.dtype.kind in "fiub" and v.ndim in (1, 2)}
    t = np.asarray(run["t"], dtype=float)
    Ts = float(run.meta.get("Ts") or (t[1] - t[0] if t.size > 1 else 1e-3))
    where, at = {"index": [1, None]}, 2
    for name, value in signals.items():
        where[name] = [at, None if value.ndim == 1 else value.shape[1]]
        at += 1 if value.ndim == 1 else value.shape[1]
    records = np.empty((t.size, at - 1))
    records[:, 0] = np.round(t / Ts)
    for name, value in signals.items():
        a, w = where[name]
        records[:, a - 1 : a - 1 + (w or 1)] = value.reshape(t.size, -1)
    meta = {k: v for k, v in run.meta.items() if isinstance(v, (str, int, float, list)) or v is None}
    ring = stream.open(at, {"kind": "run", "Ts": Ts, "signals": where, "time": "index", "meta": meta})
    period = round(Ts * 1e9)
    pacer = Pacer(period, now_ns() + period)
    for k in range(t.size):
        if stop is not None and stop():
            break
        pacer.wait(k)
        ringbuf.push(ring.array, records[k])
    return ring.counts()


def require_sdk() -> None:
    """Raise LiveError unless ``foxglove-sdk`` is installed."""
    import importlib.util

    if importlib.util.find_spec("foxglove") is None:
        raise LiveError(f"--live needs foxglove-sdk: {INSTALL_HINT}")


# -- the server process ------------------------------------------------------------------------------
class _Publisher:
    """The channels of a ring's records, and the encoding of a batch of them."""

    def __init__(self, description: dict, context) -> None:
        import foxglove

        from pkmctl.telemetry import cdr, channels

        self.Ts, self.where = float(description["Ts"]), description["signals"]
        self.d = decimation(float(description["rate"]), self.Ts)
        self.time = description.get("time", "row")
        self.kind = description.get("kind", "run")
        dummy = {name: np.zeros(1 if w is None else (1, w)) for name, (_, w) in self.where.items()}
        if self.kind == "run":  # a Run's time is a signal (/run/time); a robot log's is its counter
            dummy["t"] = np.zeros(1)
        self.plans = channels.plan(dummy, description.get("meta", {}), self.kind)
        f8 = np.dtype("<f8")
        self.ring_layout = cdr.record("pkmctl/msg/LiveRing",
                                      [("published", f8), ("dropped", f8), ("read", f8)])

        def channel(topic, layout, units=""):
            schema = foxglove.Schema(name=layout.name, encoding="ros2msg", data=layout.schema.encode())
            return foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=context,
                                    metadata={"units": units} if units else None)

        self.channels = [channel(p.topic, p.layout, p.units) for p in self.plans]
        self.ring_channel = channel("/live/ring", self.ring_layout)

    def publish(self, records: np.ndarray, counters: dict) -> tuple[int, int]:
        """Publish the records of ``records`` (rows of a ring) that the decimation keeps; the records
        and the messages published."""
        index = records[:, self.where[self.time][0]].astype(np.int64)
        keep = records[index % self.d == 0]
        if not keep.shape[0]:
            return 0, 0
        signals = {name: keep[:, at] if w is None else keep[:, at : at + w]
                   for name, (at, w) in self.where.items()}
        t = keep[:, self.where[self.time][0]] * self.Ts
        if self.kind == "run":
            signals["t"] = t
        stamps = np.round(t * 1e9).astype(np.int64)
        sent = 0
        for plan, channel in zip(self.plans, self.channels, strict=True):
            messages = _messages(plan.layout, keep.shape[0])
            plan.fill(signals, stamps)(messages, 0, keep.shape[0])
            for i in range(keep.shape[0]):
                channel.log(messages[i].tobytes(), log_time=int(stamps[i]))
            sent += keep.shape[0]
        messages = _messages(self.ring_layout, 1)
        self.ring_layout.fill(messages.view(self.ring_layout.dtype)[:, 0], stamps[-1:],
                              {k: np.array([float(counters[k])]) for k in ("published", "dropped", "read")})
        self.ring_channel.log(messages[0].tobytes(), log_time=int(stamps[-1]))
        return keep.shape[0], sent + 1


def _messages(layout, n: int) -> np.ndarray:
    out = np.empty((n, layout.size), np.uint8)
    out[:] = np.frombuffer(layout.template, np.uint8)
    return out


def serve(ring_name: str, host: str, port: int, rate: float) -> int:
    """The server process: bind, attach the ring when it appears, publish until SIGTERM; exit code.

    Prints ``listening HOST:PORT`` (or ``error REASON``, exit 2) on stdout once bound, and at the
    end ``stats {…}``: records read, kept (published), messages sent, sequence gaps, the ring's counters,
    and whether the SDK's server stopped in time (:func:`_stop`; if not, the process exits at once).

    Parameters
    ----------
    ring_name : str
        The ring's shared-memory name.
    host : str
        The address to bind.
    port : int
        The port (0: any free port).
    rate : float
        Unused here (the loop's description carries it); kept for the command line.
    """
    _normal_scheduling()  # before the SDK starts its threads: they inherit it
    import foxglove

    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *a: stop.update(now=True))
    signal.signal(signal.SIGINT, lambda *a: stop.update(now=True))
    context = foxglove.Context()
    try:
        server = foxglove.start_server(name="pkmctl", host=host, port=port, context=context,
                                       message_backlog_size=BACKLOG)
    except RuntimeError as err:
        reason = str(err).removeprefix("FoxgloveError: ")
        print(f"error {reason}", flush=True)
        return 2
    # the reader compiled (or loaded from the cache) now, not once the loop runs: on a busy machine that
    # takes seconds, and the ring holds 4 s of records
    ringbuf.read(ringbuf.off(), np.empty((1, 1)))
    print(f"listening {host}:{server.port}", flush=True)
    parent = os.getppid()
    stats = {"read": 0, "kept": 0, "messages": 0, "gaps": 0, "polls": 0, "attached": False}
    ring = None
    while ring is None and not stop["now"] and os.getppid() == parent:
        try:
            ring = ringbuf.Ring.attach(ring_name)
        except (FileNotFoundError, ValueError):  # not there yet, or not written yet (its magic comes last)
            time.sleep(0.01)
    if ring is not None:
        stats["attached"] = True
        _pump(ring, context, stop, parent, stats)
        stats["ring"] = ring.counts()
        ring.close()
        time.sleep(FLUSH_S)  # the viewers' queues sent before the server goes
    stats["stopped"] = _stop(server)
    print("stats " + json.dumps(stats), flush=True)
    if not stats["stopped"]:  # a viewer that does not read holds the SDK's threads: exit without them
        os._exit(0)
    return 0


def _normal_scheduling() -> None:
    """Put this process on the normal scheduler. Started by a process at a ``SCHED_FIFO`` priority
    (a loop that asked for one before it started the stream), it would inherit that priority and take
    the loop's CPU whenever it wakes: a task of equal real-time priority is not preempted."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):  # not Linux; or a policy this process may not leave (none known)
        pass


def _stop(server) -> bool:
    """Stop the SDK's server, waiting at most :data:`STOP_TIMEOUT_S` (see there); whether it stopped.

    Parameters
    ----------
    server : foxglove.WebSocketServer
        The server.
    """
    import threading

    stopping = threading.Thread(target=server.stop, name="live-stop", daemon=True)
    stopping.start()  # the SDK releases the GIL while it waits
    stopping.join(STOP_TIMEOUT_S)
    return not stopping.is_alive()


def _pump(ring: ringbuf.Ring, context, stop: dict, parent: int, stats: dict) -> None:
    """Read, decimate and publish until told to stop (or the loop's process is gone); then what is left."""
    publisher = _Publisher(ring.description, context)  # the channels advertised,
    ring.ready()  # then the loop may start
    out = np.empty((ring.capacity, ring.record_words))
    expected = 0
    while True:
        last = stop["now"] or os.getppid() != parent
        n = ringbuf.read(ring.array, out)
        stats["polls"] += 1
        if n:
            seq = out[:n, 0].astype(np.int64)
            stats["gaps"] += int(seq[0] != expected) + int(np.count_nonzero(np.diff(seq) != 1))
            expected = int(seq[-1]) + 1
            stats["read"] += n
            kept, sent = publisher.publish(out[:n], ring.counts())
            stats["kept"] += kept
            stats["messages"] += sent
        if last and not n:
            return
        if not n:
            time.sleep(POLL_S)


def main(argv: list[str] | None = None) -> int:
    """``python -m pkmctl.telemetry.live --ring NAME --host HOST --port PORT --rate HZ`` (:func:`serve`).

    Parameters
    ----------
    argv : list of str, optional
        The command line's arguments (default: ``sys.argv[1:]``).
    """
    summary = main.__doc__.split("\n\n")[0]  # the help shows the summary, not the Parameters section
    parser = argparse.ArgumentParser(prog="python -m pkmctl.telemetry.live", description=summary)
    parser.add_argument("--ring", required=True)
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT)
    parser.add_argument("--rate", type=float, default=DEFAULT_RATE)
    args = parser.parse_args(argv)
    return serve(args.ring, args.host, args.port, args.rate)


if __name__ == "__main__":
    sys.exit(main())
