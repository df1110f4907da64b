"""A real S3-compatible server for the tests: moto's server mode on 127.0.0.1, on a free port,
reached over HTTP by every process (no mock of the client library). Endpoint and credentials
go through the environment, as a user's would (memory_store/remote.py)."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time

BUCKET = "macarons-test"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def moto_process(port: int):
    """moto's server in a process of its own (`python -m moto.server`), so that serving does not
    share this process's interpreter lock with the clients it serves; stopped after."""
    import requests

    process = subprocess.Popen([sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                requests.get(f"http://127.0.0.1:{port}/", timeout=10)
                break
            except requests.RequestException:
                if process.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"moto's server did not start on 127.0.0.1:{port}") from None
                time.sleep(0.1)
        yield
    finally:
        process.terminate()
        process.wait(timeout=30)


@contextlib.contextmanager
def s3_server(bucket: str = BUCKET):
    """Start the server, point AWS_* at it (restored after), make `bucket`; yields the endpoint
    URL. Needs moto[server] and s3fs (both in the `test` extra)."""
    port = free_port()
    endpoint = f"http://127.0.0.1:{port}"
    stack = contextlib.ExitStack()
    env = {"AWS_ENDPOINT_URL": endpoint, "AWS_ACCESS_KEY_ID": "test", "AWS_SECRET_ACCESS_KEY": "test",
           "AWS_DEFAULT_REGION": "us-east-1"}
    saved = {key: os.environ.get(key) for key in env}
    os.environ.update(env)
    try:
        stack.enter_context(moto_process(port))
        import boto3

        boto3.client("s3", endpoint_url=endpoint).create_bucket(Bucket=bucket)
        yield endpoint
    finally:
        stack.close()
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
