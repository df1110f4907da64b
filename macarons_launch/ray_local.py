"""The run's Ray: a local Ray of its own on the loopback interface (start_local_ray), or the
cluster that ray.address names, or the Ray already running in this process; Ray's own log lines
in <run_dir>/logs/ray.log, and the processes of a Ray the run started recorded in its folder."""

from __future__ import annotations

import logging
import os
import signal
import threading
from contextlib import contextmanager
from pathlib import Path

from macarons_config.safe_files import make_folder, open_file


@contextmanager
def ray_for_run(run_dir: Path, address: str | None, num_cpus: int | None, log_to_console: bool):
    """Within: the Ray a training run uses. A Ray already running in this process (tests,
    notebooks) is used and left running; else the cluster at `address` is joined, or (address
    None) a local Ray of the run's own is started, whose processes are recorded in the run folder
    (processes.ProcessRecord) so that a launch after a crash of this driver can stop what it left.
    Yields that record (None when the run started no Ray of its own); shuts down the Ray it
    started, detaches its log file and removes the record after."""
    import ray

    owned = not ray.is_initialized()
    # A Ray this run starts on this host is the run's: what runs below this driver before it
    # starts is not (processes.ProcessRecord).
    before_ray = None
    if owned and not address:
        from macarons_launch.processes import descendants

        before_ray = descendants(os.getpid())
    ray_log = processes = None
    try:
        with sigterm_after_start() as received:
            if owned and address:
                join_cluster(address, log_to_console)
            elif owned:
                start_local_ray(num_cpus or os.cpu_count(), configure_logging=log_to_console)
        ray_log = ray_log_file(run_dir) if owned else None
        if before_ray is not None:
            from macarons_launch.processes import ProcessRecord

            processes = ProcessRecord(run_dir, before_ray)
            processes.refresh()
        if received:
            # A SIGTERM came while Ray started: the launch's handler gets it now that the session
            # is recorded, so that the stop below removes all of it (agents included).
            received[0](signal.SIGTERM, None)
        yield processes
    finally:
        if owned:
            ray.shutdown()
        close_ray_log(ray_log)
        if processes is not None:
            processes.remove()


@contextmanager
def sigterm_after_start():
    """Within (Ray's start): a SIGTERM is kept, not acted on; yields a list that then holds the
    launch's handler, to be called once Ray has started and its processes are recorded. ray.init
    would install Ray's own handler, which kills the GCS and raylet and exits, leaving the
    raylet's agents orphaned for a minute or more; it is kept from doing so for the start only
    (ray._private.utils.set_sigterm_handler, what ray.init and its node call), and the
    launch's handler is back in place after. Outside the main thread, or with no handler of the
    launch's (a Python function) installed, Ray's start is left as it is."""
    import ray._private.utils as ray_utils

    handler = signal.getsignal(signal.SIGTERM) if threading.current_thread() is threading.main_thread() else None
    if not callable(handler):
        yield []
        return
    kept: list = []
    installer = ray_utils.set_sigterm_handler
    signal.signal(signal.SIGTERM, lambda signum, frame: kept.append(signum))
    ray_utils.set_sigterm_handler = lambda sigterm_handler: None
    received: list = []
    try:
        yield received
    finally:
        ray_utils.set_sigterm_handler = installer
        # Also over any handler Ray's core worker installed from C while it started.
        signal.signal(signal.SIGTERM, handler)
        if kept:
            received.append(handler)


def join_cluster(address: str, log_to_console: bool) -> None:
    """Join the cluster at `address` (host:port of its head's GCS, or "auto"). A head on the
    loopback interface (a cluster of nodes on this machine, started with --node-ip-address=127.0.0.1)
    is joined from 127.0.0.1 too: Ray would otherwise take this driver's node to be the
    machine's outward address and find no raylet of the cluster there."""
    import ray
    from ray._private import ray_constants

    host = address.rsplit(":", 1)[0] if ":" in address else address
    if host not in (LOOPBACK, "localhost"):
        ray.init(address=address, include_dashboard=False, configure_logging=log_to_console)
        return
    # As in start_local_ray: Ray replaces a loopback address (the head's and this node's) with
    # the machine's outward one unless it holds that no cluster can form; for this join only.
    switch = ray_constants.ENABLE_RAY_CLUSTER
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        ray.init(address=address, include_dashboard=False, configure_logging=log_to_console,
                 _node_ip_address=LOOPBACK)
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = switch


def close_ray_log(handler: logging.Handler | None) -> None:
    """Detach and close what ray_log_file returned (None: nothing to do)."""
    if handler is not None:
        logging.getLogger("ray").removeHandler(handler)
        handler.close()


def ray_log_file(run_dir: Path) -> logging.Handler:
    """Ray's own log lines of the driver (its "ray" logger: cluster start, warnings) go to
    <run_dir>/logs/ray.log instead of the console, which keeps the run's own lines; Ray was
    started with configure_logging off, so it printed none (ray.log_to_console=true keeps them on
    the console as well). Returns the handler, removed when the run ends (the next job of a
    sweep writes its own folder's)."""
    import ray

    folder = make_folder(Path(run_dir) / "logs")
    handler = _LogFile(open_file(folder / "ray.log", "a"))
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logger = logging.getLogger("ray")
    logger.addHandler(handler)
    if logger.level == logging.NOTSET or logger.level > logging.INFO:
        logger.setLevel(logging.INFO)
    context = ray.get_runtime_context()
    logger.info("Ray %s, node %s, gcs %s (session %s)", ray.__version__, ray.util.get_node_ip_address(),
                context.gcs_address, getattr(ray._private.worker.global_worker.node, "session_name", "?"))
    return handler


class _LogFile(logging.StreamHandler):
    """A log file opened by the caller (never through a link: safe_files.open_file), closed
    with the handler (logging.FileHandler opens its own, following links)."""

    def close(self) -> None:
        try:
            self.flush()
            self.stream.close()
        finally:
            super().close()


LOOPBACK = "127.0.0.1"


def start_local_ray(num_cpus: int, configure_logging: bool = True) -> None:
    """Start the run's own Ray on this machine (ray.address null), every server of it bound to
    the loopback interface: the GCS, the raylet (node and object managers), the driver's and
    the workers' core workers, the dashboard and runtime-env agents. Another host reaches none
    of them; a cluster is joined with ray.address (docs/system.md, Safety and failure)."""
    import ray
    from ray._private import ray_constants

    # Ray binds its servers to the node's address, but replaces a loopback address given as
    # the node's with the machine's outward one unless it holds that no cluster can form (its
    # switch for Windows and macOS, read at import into ENABLE_RAY_CLUSTER). Set for this
    # start only: once started, Ray takes the node's address from the node.
    switch = ray_constants.ENABLE_RAY_CLUSTER
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        # "local": a new Ray of the run's own, never one that RAY_ADDRESS or a `ray start`
        # on this machine points at. Ray's own metrics are not used here; collecting them
        # costs its agents CPU beside the explorers.
        ray.init(address="local", num_cpus=num_cpus, include_dashboard=False, dashboard_host=LOOPBACK,
                 configure_logging=configure_logging,
                 _node_ip_address=LOOPBACK, _system_config={"enable_metrics_collection": False})
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = switch
    node = ray.util.get_node_ip_address()
    if node != LOOPBACK:  # a Ray that resolves addresses otherwise: refuse rather than listen outward
        ray.shutdown()
        raise RuntimeError(f"the run's local Ray started on {node}, not on the loopback interface {LOOPBACK}; "
                           f"this Ray version ({ray.__version__}) needs another way to keep it local")
