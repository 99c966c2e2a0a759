"""The distributed backend: each study task is a Ray core task.

``address=None`` starts a private local Ray for the study and shuts it down at the end;
``"auto"`` joins the cluster that ``ray start`` runs on this machine, and ``"ray://host:port"``
a remote one through Ray Client. A Ray already initialized by the caller is used as it is and
left running.

Retries are not Ray's (``max_retries=0`` on the task): the study runner retries a failed or
lost task itself, so both backends retry the same way and log the same lines. When the driver
dies, Ray ends the tasks it owns: the workers leased to a dead job are killed by their raylet.
"""

from __future__ import annotations

import logging
import socket

from torch_mapirl._optional import require
from torch_mapirl.errors import ArgumentError
from torch_mapirl.studies._backends import WorkerDied
from torch_mapirl.studies._task_execution import execute_task

__all__ = ["RayBackend", "check_reachable"]


# A cluster's head answers a TCP connection at once; ray.init itself retries a dead address for minutes.
_CONNECT_SECONDS = 5.0


def check_reachable(address: str) -> None:
    """Refuse, within seconds, an address no Ray head answers at (``ray.init`` would hang on it).

    Args:
        address: ``"host:port"`` (a head's GCS) or ``"ray://host:port"`` (Ray Client).

    Raises:
        ArgumentError: The address is not of either form, its host does not resolve, or nothing
            accepts a connection at its port within 5 s.
    """
    target = address[len("ray://") :] if address.startswith("ray://") else address
    host, colon, port = target.rpartition(":")
    if not colon or not host or not port.isdigit():
        raise ArgumentError(
            f"address {address!r} is not 'host:port', 'ray://host:port' or 'auto' "
            "(the address `ray start --head` printed)"
        )
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host  # an IPv6 literal, [::1]:6379
    try:
        socket.create_connection((host, int(port)), timeout=_CONNECT_SECONDS).close()
    except OSError as error:
        raise ArgumentError(
            f"no Ray cluster answers at address {address!r} ({type(error).__name__}: {error}); start one with "
            "`ray start --head` and pass the address it prints, or omit the address for a private local Ray"
        ) from error


class RayBackend:
    """Submit tasks to Ray with ``num_cpus`` each.

    Args:
        address: Ray address (see the module docstring).
        num_cpus: CPUs each task reserves; it also runs with that many torch threads.
        local_cpus: CPUs of the private local Ray (only when ``address`` is ``None``).
    """

    def __init__(self, address: str | None, num_cpus: int, local_cpus: int) -> None:
        ray = require("ray", "ray", "the Ray backend")

        self._ray = ray
        self._owned = not ray.is_initialized()
        if self._owned and address not in (None, "auto", "local"):
            check_reachable(address)  # before ray.init, which retries a dead address for minutes
        if self._owned:
            options = {"num_cpus": local_cpus} if address is None else {}
            # "local": a private Ray even when `ray start` runs one on this machine
            ray.init(
                address="local" if address is None else address,
                include_dashboard=False,
                logging_level=logging.WARNING,
                **options,
            )
        self._num_cpus = num_cpus
        self._remote = ray.remote(execute_task).options(num_cpus=num_cpus, max_retries=0, retry_exceptions=False)

    @property
    def parallel(self) -> int:
        """Tasks the cluster runs at once now (read each time, so added nodes count)."""
        return max(1, int(self._ray.cluster_resources().get("CPU", 0) // self._num_cpus))

    @property
    def in_flight_limit(self) -> int:
        """Twice [`parallel`][] (one cluster query).

        The second half waits in Ray's queue: it keeps every worker busy between two driver
        polls, and it is the pending demand an autoscaling cluster grows on.
        """
        return 2 * self.parallel

    def submit(self, task):
        """Submit ``task``; returns its object ref."""
        return self._remote.remote(task.worker, task.arguments, task.files_argument, self._num_cpus)

    def wait(self, handles: list, timeout: float) -> list[tuple]:
        """The refs among ``handles`` that finish within ``timeout`` seconds, with outcomes."""
        ready, _ = self._ray.wait(handles, num_returns=1, timeout=timeout)
        out = []
        for ref in ready:
            try:
                out.append((ref, self._ray.get(ref)))
            except self._ray.exceptions.RayTaskError as error:
                out.append((ref, error.as_instanceof_cause()))
            except self._ray.exceptions.RayError as error:  # worker or node lost
                out.append((ref, WorkerDied(f"{type(error).__name__}: {error}")))
        return out

    def cancel(self, handles: list) -> None:
        """Stop ``handles`` now, running ones included (their workers are killed)."""
        for ref in handles:
            self._ray.cancel(ref, force=True)

    def close(self) -> None:
        """Shut down the private local Ray (a joined or caller's Ray stays up)."""
        if self._owned:
            self._ray.shutdown()
