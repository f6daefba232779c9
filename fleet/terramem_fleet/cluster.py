"""Connecting to Ray: a local instance, a running cluster, or Ray Client."""

from __future__ import annotations

import logging
import os
import sys
from typing import Any, Dict, Mapping, Optional

import ray

import terramem_fleet


class ConnectError(RuntimeError):
    """Ray could not be started or reached."""


def describe_address(address: Optional[str], environ: Mapping[str, str]) -> str:
    """Where :func:`connect` will go, in words."""
    if address:
        return address
    if environ.get("RAY_ADDRESS"):
        return f"{environ['RAY_ADDRESS']} (from RAY_ADDRESS)"
    return "a new local Ray instance"


def connect(address: Optional[str], num_cpus: Optional[int], quiet: bool,
            environ: Optional[Mapping[str, str]] = None) -> bool:
    """Connect this process to Ray; True if it did so (and should shut Ray down after).

    ``address`` None means RAY_ADDRESS if set, else a new local instance with
    ``num_cpus`` CPUs (all of the machine's if None). ``auto`` joins the
    cluster running on this machine (``ray start --head``); ``ray://host:10001``
    uses Ray Client. If Ray is already connected in this process (a caller
    that did ``ray.init`` itself) it is used as it is and False is returned.

    The job's runtime environment ships this package to the workers
    (``py_modules``), so nodes need Ray and the terramem binary, not
    terramem-fleet itself.
    """
    if ray.is_initialized():
        return False
    env = os.environ if environ is None else environ
    if not address:
        address = env.get("RAY_ADDRESS") or None
    kwargs: Dict[str, Any] = dict(
        # A path, not the module object: Ray Client cannot pickle modules.
        runtime_env={"py_modules": [os.path.dirname(os.path.abspath(terramem_fleet.__file__))]},
        logging_level=logging.WARNING if quiet else logging.INFO,
    )
    if quiet:
        kwargs["log_to_driver"] = False
    if address is None or address == "local":
        # "local" always starts a new instance; plain ray.init() would join a
        # cluster it finds recorded in /tmp/ray (even a stale record).
        address = "local"
        kwargs["num_cpus"] = num_cpus
        kwargs["include_dashboard"] = False
    elif num_cpus is not None and not quiet:
        print("terramem-fleet: --num-cpus is for a local Ray only; ignored with an address",
              file=sys.stderr)
    try:
        ray.init(address=address, **kwargs)
    except (ConnectionError, RuntimeError, ValueError, OSError) as err:
        where = describe_address(None if address == "local" else address, env)
        first = next((line for line in str(err).splitlines() if line.strip()), type(err).__name__)
        raise ConnectError(f"cannot connect to Ray at {where}: {first}") from err
    return True
