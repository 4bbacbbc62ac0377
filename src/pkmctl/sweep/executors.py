"""Where a sweep's chunks run: local processes or a Dask distributed cluster.

Local processes are **forked from the sweep's process** on Linux (:func:`fork_pool`): they start
with every module the sweep has imported and nothing to load but the compiled kernels, where
processes started afresh (joblib/loky, the fallback) spend more than a second each importing
NumPy, SciPy, Numba and pkmctl before their first run. Forking is safe while the sweep's process
has no thread pool that a child would inherit broken. Numba's thread pool starts with the first
threaded batch (or ``numba.set_num_threads``); its ``workqueue`` and ``tbb`` layers are fork-safe,
but the ``omp`` layer, which Numba picks wherever GNU OpenMP is installed, is not: a process that
has started it runs its workers with loky (:attr:`LocalExecutor.started` says which).
A local worker watches its parent and exits when the sweep's main process dies
(:func:`~pkmctl.sweep.runs.watch_parent`). A Dask scheduler address is checked before use: the
client connects with a timeout and asks the scheduler for its identity, so an address that is not a
Dask scheduler (an HTTP server, a closed port, an unroutable host) is refused within
:data:`CONNECT_TIMEOUT` seconds with one line. ``tls://`` addresses use Dask's TLS with the
certificates given (:class:`distributed.security.Security`), or those of the Dask configuration.
"""

from __future__ import annotations

import asyncio
import os
import sys
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

from pkmctl.errors import SetupError
from pkmctl.sweep.runs import run_chunk

__all__ = [
    "CONNECT_TIMEOUT", "DaskExecutor", "LocalExecutor", "TLS", "check_address", "executor", "fork_pool",
    "probe_scheduler"
]

CONNECT_TIMEOUT = 10.0
"""Seconds allowed to reach a Dask scheduler and hear its identity."""


def fork_pool(workers: int):
    """A pool of ``workers`` processes forked from this one, or None where forking is not safe: not
    Linux, or Numba's thread pool already started with a threading layer that is not fork-safe.

    Parameters
    ----------
    workers : int
        Processes.
    """
    if sys.platform != "linux":
        return None
    from numba.np.ufunc import parallel

    if parallel._is_initialized:
        import numba

        if numba.threading_layer() not in ("workqueue", "tbb"):
            return None
    import multiprocessing

    import pkmctl.simulation  # noqa: F401 - what every chunk runs, imported once here for every child

    return multiprocessing.get_context("fork").Pool(workers, initializer=_fresh_streams)


def _fresh_streams() -> None:
    """In a forked worker: standard streams of its own (a thread of the parent, such as a progress bar's,
    may have held their locks at the fork)."""
    sys.stdout = open(1, "w", closefd=False)  # noqa: SIM115 - the process's stream, for its lifetime
    sys.stderr = open(2, "w", closefd=False)  # noqa: SIM115


def _chunk(args: tuple) -> list[dict]:
    """:func:`run_chunk` of one ``(base, chunk, log_dir, signals_dir, parent_pid, share)``."""
    base, chunk, log_dir, signals_dir, parent_pid, share = args
    return run_chunk(base, chunk, log_dir, signals_dir, 1, parent_pid=parent_pid, share=share)


class LocalExecutor:
    """Processes on this machine, forked from this one where safe (:func:`fork_pool`), else
    joblib/loky's; ``workers = 1`` runs in this process."""

    def __init__(self, workers: int = 1):
        self.workers = max(1, int(workers))
        self.writes_logs = True
        self.started = "this process" if self.workers == 1 else None  # then "forked" or "loky"
        self.max_chunk = 64  # measured: a chunk costs 0.7 ms besides its runs (3 ms each for Table 4)

    def map_chunks(self, base: dict, chunks: list, log_dir: str | None, signals_dir: str | None,
                   meanwhile: Callable[[], object] | None = None) -> Iterator[list[dict]]:
        """Run chunks, yielding each one's rows as it completes; ``meanwhile()`` is called once the
        workers run (not with one process: it would take the runs' time).

        Parameters
        ----------
        base : dict
            Base scenario data.
        chunks : list of list of (int, dict)
            The chunks, each a list of ``(run_id, point)`` pairs (:func:`~pkmctl.sweep.runs.run_chunk`).
        log_dir : str or None
            Folder where each worker appends the rows of its chunks as they finish (None: not logged).
        signals_dir : str or None
            Folder where each finished run's signals are saved (None: not saved).
        meanwhile : callable, optional
            Called without arguments once the workers run (with one process: never).

        Yields
        ------
        list of dict
            The rows of one chunk, in the order the chunks complete.
        """
        if self.workers == 1:  # one process: the batch uses every core through Numba's threads
            for chunk in chunks:
                yield run_chunk(base, chunk, log_dir, signals_dir)
            return
        me = os.getpid()
        pool = fork_pool(self.workers)
        self.started = "loky" if pool is None else "forked"
        if pool is None:
            from joblib import Parallel, delayed

            par = Parallel(n_jobs=self.workers, return_as="generator_unordered")
            results = par(delayed(run_chunk)(base, c, log_dir, signals_dir, 1, parent_pid=me,
                                             share=self.workers) for c in chunks)
            if meanwhile:
                meanwhile()
            yield from results
            return
        if meanwhile:
            meanwhile()  # after the fork: the children have none of its threads
        try:
            yield from pool.imap_unordered(_chunk, [(base, c, log_dir, signals_dir, me, self.workers)
                                                    for c in chunks])
            pool.close()
        except BaseException:  # an error, an interrupt, or a consumer that stopped: no worker goes on
            pool.terminate()
            raise
        finally:
            pool.join()

    def map(self, func: Callable, items: Iterable) -> list:
        """``[func(x) for x in items]`` across the workers, in order (for the optimiser).

        Parameters
        ----------
        func : callable
            Function of one item; with several workers it must pickle (a module-level function).
        items : iterable
            The arguments, one call each.
        """
        items = list(items)
        if self.workers == 1:
            return [func(x) for x in items]
        from joblib import Parallel, delayed

        return Parallel(n_jobs=self.workers, prefer="processes")(delayed(func)(x) for x in items)

    def close(self) -> None:
        """Nothing to release."""


@dataclass(frozen=True)
class TLS:
    """Certificates for a ``tls://`` scheduler (None: take them from the Dask configuration).

    Parameters
    ----------
    ca_file : str, optional
        Certificate authority that signed the scheduler's certificate.
    cert : str, optional
        This client's certificate.
    key : str, optional
        This client's private key (when not in ``cert``).
    """

    ca_file: str | None = None
    cert: str | None = None
    key: str | None = None

    def security(self):
        """The :class:`distributed.security.Security` of these files."""
        from distributed.security import Security

        if not any((self.ca_file, self.cert, self.key)):
            return Security()
        for path in (self.ca_file, self.cert, self.key):
            if path and not os.path.exists(path):
                raise SetupError(f"TLS file {path} does not exist")
            if path and not os.path.isfile(path):
                raise SetupError(f"TLS file {path} is not a file")
        return Security(tls_ca_file=self.ca_file, tls_client_cert=self.cert, tls_client_key=self.key,
                        require_encryption=True)


def probe_scheduler(address: str, security, timeout: float = CONNECT_TIMEOUT) -> dict:
    """Connect to ``address`` and ask for the scheduler's identity, within ``timeout`` seconds.

    Parameters
    ----------
    address : str
        ``tcp://HOST:PORT`` or ``tls://HOST:PORT``, checked by :func:`check_address`.
    security : distributed.security.Security
        The connection's certificates (:meth:`TLS.security`).
    timeout : float
        Seconds allowed for the TCP connection and, again, for the identity exchange.

    Returns
    -------
    dict
        The scheduler's identity (``"type": "Scheduler"``, its address, its workers).

    Raises
    ------
    SetupError
        If nothing answers, or what answers is not a Dask scheduler.
    """
    from distributed.comm import connect

    _reach(address, timeout)

    async def identity():
        comm = await connect(address, timeout=timeout, **security.get_connection_args("client"))
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    try:
        answer = asyncio.run(asyncio.wait_for(identity(), timeout))
    except TimeoutError:
        raise SetupError(f"no Dask scheduler answered at {address} within {timeout:g} s") from None
    except (OSError, MemoryError, ValueError, TypeError, KeyError, EOFError) as err:
        raise SetupError(f"{address} is not a Dask scheduler ({type(err).__name__}: "
                         f"{' '.join(str(err).split())[:120]})") from None
    except Exception as err:  # distributed raises its own CommClosedError and friends
        raise SetupError(f"cannot reach a Dask scheduler at {address} ({type(err).__name__}: "
                         f"{' '.join(str(err).split())[:120]})") from None
    if not isinstance(answer, dict) or answer.get("type") != "Scheduler":
        raise SetupError(f"{address} answered, but not as a Dask scheduler")
    return answer


def _reach(address: str, timeout: float) -> None:
    """Open and close a plain TCP connection to ``address``'s host and port, so that a closed port, an
    unknown host or a silent one is named as such (Dask's own connect retries until its timeout and
    says only that it timed out).

    Parameters
    ----------
    address : str
        ``tcp://HOST:PORT`` or ``tls://HOST:PORT``, checked by :func:`check_address`.
    timeout : float
        Seconds to wait for the connection.

    Raises
    ------
    SetupError
        If nothing listens there, the host is unknown, or nothing answers within ``timeout``.
    """
    import socket

    host, _, port = address.partition("://")[2].rpartition(":")
    host = host.strip("[]")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except ConnectionRefusedError:
        raise SetupError(f"nothing listens at {address} (connection refused): start `dask scheduler` "
                         "there, or check the address") from None
    except socket.gaierror as err:
        raise SetupError(f"--scheduler {address}: unknown host {host!r} ({err.strerror})") from None
    except TimeoutError:
        raise SetupError(f"no answer from {host}:{port} within {timeout:g} s (unroutable, or filtered by "
                         "a firewall)") from None
    except OSError as err:
        raise SetupError(f"cannot reach {address}: {err.strerror or err}") from None


def check_address(address: str, tls: TLS | None) -> None:
    """Refuse a scheduler address that cannot be one, before anything connects: a scheme other than
    ``tcp://`` or ``tls://``, no port or one outside 1–65535, TLS files with a ``tcp://`` address, or a
    ``tls://`` address without a CA and a client certificate (or Dask's TLS configuration).

    Parameters
    ----------
    address : str
        The ``--scheduler`` address.
    tls : TLS or None
        The certificates given.

    Raises
    ------
    SetupError
        Naming what is wrong.
    """
    scheme, sep, rest = address.partition("://")
    if not sep or scheme not in ("tcp", "tls"):
        raise SetupError(f"--scheduler expects tcp://HOST:PORT or tls://HOST:PORT, got {address!r}")
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise SetupError(f"--scheduler {address!r}: needs a host and a port in 1-65535")
    files = tls is not None and any((tls.ca_file, tls.cert, tls.key))
    if files and scheme == "tcp":
        raise SetupError(f"--tls-ca-file, --tls-cert and --tls-key need a tls:// scheduler, got {address!r}")
    if scheme == "tls" and not files:
        import dask

        if not dask.config.get("distributed.comm.tls.client.cert", None):
            raise SetupError(f"--scheduler {address!r} is TLS: give --tls-ca-file and --tls-cert (and "
                             "--tls-key), or set them in Dask's configuration")


class DaskExecutor:
    """A Dask distributed cluster (``dask scheduler`` / ``dask worker``) at ``address``.

    Parameters
    ----------
    address : str
        ``tcp://HOST:PORT`` or ``tls://HOST:PORT``.
    tls : TLS, optional
        Certificates for ``tls://``.
    """

    def __init__(self, address: str, tls: TLS | None = None):
        try:
            from distributed import Client
        except ImportError:
            raise SetupError("--scheduler needs Dask: pip install 'pkmctl[distributed]'") from None
        check_address(address, tls)
        security = (tls or TLS()).security()
        probe_scheduler(address, security)
        try:
            self.client = Client(address, timeout=f"{CONNECT_TIMEOUT:g}s", security=security)
        except (OSError, TimeoutError) as err:
            raise SetupError(f"cannot reach the Dask scheduler at {address}: {err}") from None
        self.writes_logs = False
        self.workers = max(1, sum(self.client.nthreads().values()))
        self.max_chunk = 64  # larger tasks: the scheduler's per-task cost is a few milliseconds

    def map_chunks(self, base, chunks, log_dir, signals_dir, meanwhile=None) -> Iterator[list[dict]]:
        """Submit every chunk; yield each one's rows as it completes (the client logs them);
        ``meanwhile()`` is called once they are submitted.

        Parameters
        ----------
        base : dict
            Base scenario data.
        chunks : list of list of (int, dict)
            The chunks, each a list of ``(run_id, point)`` pairs, one task each.
        log_dir : str or None
            Unused: the workers log nothing, the client logs the rows it receives.
        signals_dir : str or None
            If not None, each worker returns its runs' signals in their rows (``"__signals__"``) for
            the client to save there.
        meanwhile : callable, optional
            Called without arguments once every chunk is submitted.

        Yields
        ------
        list of dict
            The rows of one chunk, in the order the chunks complete.
        """
        from distributed import as_completed

        futures = [self.client.submit(run_chunk, base, c, None, None, 1, pure=False,
                                      return_signals=signals_dir is not None) for c in chunks]
        if meanwhile:
            meanwhile()
        for fut in as_completed(futures):
            yield fut.result()

    def map(self, func: Callable, items: Iterable) -> list:
        """``[func(x) for x in items]`` on the cluster, in order.

        Parameters
        ----------
        func : callable
            Function of one item, sent to the workers (it must pickle).
        items : iterable
            The arguments, one task each.
        """
        futures = self.client.map(func, list(items), pure=False)
        return self.client.gather(futures)

    def close(self) -> None:
        """Disconnect from the scheduler."""
        self.client.close()


def executor(workers: int = 1, scheduler: str | None = None, tls: TLS | None = None):
    """A :class:`DaskExecutor` if ``scheduler`` is given, else a :class:`LocalExecutor`.

    Parameters
    ----------
    workers : int
        Local processes (ignored with a scheduler: the cluster's threads are its workers).
    scheduler : str, optional
        ``tcp://HOST:PORT`` or ``tls://HOST:PORT`` of a Dask scheduler.
    tls : TLS, optional
        Certificates for a ``tls://`` scheduler.
    """
    return DaskExecutor(scheduler, tls) if scheduler else LocalExecutor(workers)
