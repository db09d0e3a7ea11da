"""Connecting to Ray: a private local cluster, or an existing one (`auto`, `ray://`)."""

from __future__ import annotations

import contextlib
import logging
import os
import secrets
import shutil
import tempfile
from pathlib import Path
from typing import Iterator


@contextlib.contextmanager
def ray_cluster(
    address: str, num_cpus: int | None = None, temp_dir: str | None = None
) -> Iterator[None]:
    """Ray, initialised for the `with` block and shut down after it.

    `address = "local"` starts a private single-machine cluster: `num_cpus` CPUs (default
    all of `os.cpu_count()`), no dashboard, its session files in `temp_dir` (default a new
    directory under the system temp dir, removed afterwards). It writes nothing to the
    user's home: Ray (>= 2.59) turns on token authentication for a local cluster and, with
    no token given, stores a new one in `~/.ray/auth_token`; this cluster gets a random
    token in `RAY_AUTH_TOKEN` instead (the process's environment, inherited by Ray's own
    processes), unless the caller set `RAY_AUTH_TOKEN`, `RAY_AUTH_TOKEN_PATH` or
    `RAY_AUTH_MODE` itself. Usage statistics stay off unless `RAY_USAGE_STATS_ENABLED`
    says otherwise.

    Any other address (`auto`: the cluster this machine belongs to, as `ray start` left
    it; `ray://HOST:PORT`: Ray Client) connects to an existing cluster with the caller's
    own Ray settings (token, namespace).
    """
    import ray

    created_temp: str | None = None
    if address == "local":
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        if not any(k in os.environ for k in ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH", "RAY_AUTH_MODE")):
            os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
        if temp_dir is None:
            # Short: Ray's Unix sockets live below it (a socket path has at most 107 bytes).
            created_temp = tempfile.mkdtemp(prefix="rsm-ray-")
            temp_dir = created_temp
        else:
            Path(temp_dir).mkdir(parents=True, exist_ok=True)
            temp_dir = str(Path(temp_dir).resolve())
        ray.init(
            num_cpus=num_cpus or os.cpu_count() or 1,
            include_dashboard=False,
            _temp_dir=temp_dir,
            logging_level=logging.WARNING,
            log_to_driver=False,
        )
    else:
        ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()
        if created_temp is not None:
            shutil.rmtree(created_temp, ignore_errors=True)
