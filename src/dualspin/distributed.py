"""Dask support (optional extra ``dualspin[dask]``): the same chunks, on a cluster.

Chunks are defined by the grid (sweep) or by the sample index and seed
(Monte Carlo) alone, never by the worker that runs them, so a Dask run
returns exactly what the local run returns.
"""

from __future__ import annotations

from .errors import DualSpinError


def connect(address: str, timeout: float = 10.0):
    """A ``dask.distributed.Client``: ``"local"`` starts a LocalCluster on this machine."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise DualSpinError("--dask needs the optional extra: pip install 'dualspin[dask]'", "--dask") from None
    try:
        if address == "local":
            cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            return Client(cluster)
        return Client(address, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as e:
        raise DualSpinError(f"cannot reach the Dask scheduler at {address!r}: {e}", "--dask") from None


def close(client) -> None:
    """Close a client (and the LocalCluster it started)."""
    cluster = getattr(client, "cluster", None)
    client.close()
    if cluster is not None:
        cluster.close()
