"""The supervisor of ``valve-life serve --workers N`` and the workers' metric files.

uvicorn's supervisor (``uvicorn.supervisors.Multiprocess``) starts the worker
processes, restarts one that dies and replaces them on SIGHUP. In Prometheus
multi-process mode (:mod:`app.core.metrics`) each worker writes its metrics to
files named by its pid in the shared directory; the live gauges
(``valve_life_requests_in_progress``, mode ``livesum``) would keep counting a
worker that exited, with whatever it had in progress then. :class:`Supervisor`
marks a worker's files dead (``prometheus_client.multiprocess.mark_process_dead``:
its live-gauge files go, its counters and histograms stay in the totals) as soon
as it sees the worker gone, in the supervisor's own loop (every 0.5 s), whether it
exited, was killed or was retired; :func:`clean` empties the directory at server
start, so nothing of an earlier run is counted.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

from prometheus_client import multiprocess as prometheus_mp
from uvicorn import Config
from uvicorn.supervisors import Multiprocess


def clean(directory: str) -> None:
    """Empty (or make) the metrics directory: at server start, before any worker."""
    shutil.rmtree(directory, ignore_errors=True)
    os.makedirs(directory, exist_ok=True)


def file_pids(directory: str) -> set[int]:
    """The pids that have metric files in ``directory`` (``<kind>_<pid>.db``)."""
    out = set()
    for path in Path(directory).glob("*.db"):
        tail = path.stem.rsplit("_", 1)[-1]
        if tail.isdigit():
            out.add(int(tail))
    return out


class Supervisor(Multiprocess):
    """uvicorn's worker supervisor that marks a gone worker's metric files dead.

    Parameters
    ----------
    config : uvicorn.Config
        The server's configuration (``workers`` processes).
    sockets : list of socket
        The bound listening sockets the workers share.
    directory : str
        The Prometheus multi-process directory of the workers.
    """

    def __init__(self, config: Config, sockets: list[Any], directory: str) -> None:
        super().__init__(config, sockets)
        self.directory = directory
        self.marked: set[int] = set()

    def mark_gone(self) -> list[int]:
        """Mark dead the files of every pid that is not a live worker (once per
        pid, until a new worker has that pid again); the pids marked now."""
        live = {p.pid for p in self.processes if p.process.is_alive()}
        self.marked -= live  # a reused pid: a new worker's files
        gone = sorted(file_pids(self.directory) - live - self.marked - {os.getpid()})
        for pid in gone:
            prometheus_mp.mark_process_dead(pid, self.directory)
            self.marked.add(pid)
        return gone

    def keep_subprocess_alive(self) -> None:
        """uvicorn's check (a dead or hung worker is restarted), then the sweep."""
        super().keep_subprocess_alive()
        self.mark_gone()

    def join_all(self) -> None:
        """Wait for every worker to exit (at shutdown), then mark them dead."""
        super().join_all()
        self.mark_gone()


def run(directory: str, **options: Any) -> None:
    """Serve with ``options`` (``uvicorn.Config``'s, ``workers`` > 1) under a
    :class:`Supervisor` of the metrics ``directory``."""
    config = Config(**options)
    sock = config.bind_socket()
    try:
        Supervisor(config, [sock], directory).run()
    except KeyboardInterrupt:
        pass
    finally:
        sock.close()
