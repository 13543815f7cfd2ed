"""Fetching many small files over HTTP robustly, with the standard library only.

Why: a dataset is hundreds of files from a public host; a run must survive flaky connections
(retries with exponential backoff on 5xx, 429, resets and timeouts, but not on 404, which will
not heal) and resume after an interruption without fetching again what it already has.  Each
file is written to ``<name>.part`` and renamed into place only when complete, so a file at its
final name is always whole and a rerun can trust it.
"""
from __future__ import annotations

import http.client
import os
import socket
import threading
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Callable, Iterable, Sequence

from tqdm import tqdm

DEFAULT_BACKOFF_S: tuple[float, ...] = (1, 2, 4, 8, 16, 32)
"""Seconds to wait before each retry; its length is the number of retries."""
DEFAULT_TIMEOUT_S = 60.0
USER_AGENT = "uav-adaptive-mapping-sim dataset downloader (python urllib)"
_CHUNK = 1 << 16


class DownloadError(RuntimeError):
    """A file could not be fetched (or, in subclasses, is unusable); names its URL and local path."""

    def __init__(self, message: str, url: str = "", path: str | Path = ""):
        super().__init__(message)
        self.url, self.path = url, str(path)


class MissingFileError(DownloadError):
    """The server says the file does not exist (HTTP 404 or 410)."""


_TRANSIENT_OS_ERRORS = (ConnectionError, TimeoutError, socket.gaierror)  # resets, refusals, timeouts, DNS


def is_transient(exc: BaseException) -> bool:
    """Whether retrying may help: server errors, rate limits, resets, timeouts, cut-off bodies.

    Not: 404 and other client errors, nor local errors such as a full disk.
    """
    if isinstance(exc, urllib.error.HTTPError):
        return exc.code >= 500 or exc.code in (408, 429)
    if isinstance(exc, urllib.error.URLError):
        return isinstance(exc.reason, _TRANSIENT_OS_ERRORS)
    if isinstance(exc, http.client.InvalidURL):
        return False
    return isinstance(exc, (http.client.HTTPException, *_TRANSIENT_OS_ERRORS))


def _download(url: str, part: Path, timeout: float) -> None:
    """One attempt: stream `url` into `part`, checking the length the server announced."""
    req = urllib.request.Request(url, headers={"User-Agent": USER_AGENT})
    with urllib.request.urlopen(req, timeout=timeout) as resp, open(part, "wb") as fh:
        expected = resp.headers.get("Content-Length")
        got = 0
        while chunk := resp.read(_CHUNK):
            fh.write(chunk)
            got += len(chunk)
        if expected is not None and expected.isdigit() and got != int(expected):
            raise http.client.IncompleteRead(b"", int(expected) - got)
        fh.flush()
        os.fsync(fh.fileno())


def fetch(
    url: str, dest: str | Path, backoff: Sequence[float] = DEFAULT_BACKOFF_S,
    timeout: float = DEFAULT_TIMEOUT_S, sleep: Callable[[float], None] = time.sleep,
) -> bool:
    """Fetch `url` to `dest` unless it is already there; True when it was fetched.

    Retries transient errors after backoff[0], backoff[1], ... seconds; raises MissingFileError on
    404/410 and DownloadError on any other failure, both naming the URL and the local path.
    """
    dest = Path(dest)
    if dest.is_file():
        return False
    dest.parent.mkdir(parents=True, exist_ok=True)
    part = dest.with_name(dest.name + ".part")
    attempt = 0
    try:
        while True:
            try:
                _download(url, part, timeout)
                os.replace(part, dest)
                return True
            except urllib.error.HTTPError as exc:
                exc.close()
                if exc.code in (404, 410):
                    raise MissingFileError(f"missing file (HTTP {exc.code}): {url} (for {dest})", url, dest) from None
                err: BaseException = exc
            except urllib.error.URLError as exc:
                if isinstance(exc.reason, FileNotFoundError):  # a file:// mirror without the file
                    raise MissingFileError(f"missing file: {url} (for {dest})", url, dest) from None
                err = exc
            except (http.client.HTTPException, OSError) as exc:
                err = exc
            if not is_transient(err) or attempt >= len(backoff):
                tries = f" after {attempt + 1} tries" if attempt else ""
                raise DownloadError(f"could not fetch {url} (for {dest}){tries}: {_describe(err)}", url, dest) from None
            sleep(backoff[attempt])
            attempt += 1
    finally:
        if part.exists():
            part.unlink()


def _describe(exc: BaseException) -> str:
    if isinstance(exc, urllib.error.HTTPError):
        return f"HTTP {exc.code} {exc.reason}"
    if isinstance(exc, urllib.error.URLError):
        return str(exc.reason)
    if isinstance(exc, http.client.IncompleteRead):
        return f"connection closed with {exc.expected} bytes still to come"
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def fetch_all(
    jobs: Iterable[tuple[str, str | Path]], workers: int = 4, progress: bool = True, desc: str = "download",
    **fetch_kw,
) -> int:
    """Fetch every (url, dest) not yet on disk with `workers` threads; the number fetched.

    The progress bar counts all files, starting at those already on disk.  The first failure (or
    Ctrl-C) stops the run and is raised: queued files are cancelled, retries waiting on backoff
    give up, files in flight finish or are discarded, so nothing is left half-written.
    fetch_kw: passed to fetch (backoff, timeout; sleep replaces the interruptible backoff wait).
    """
    jobs = list(jobs)
    todo = [(url, Path(dest)) for url, dest in jobs if not Path(dest).is_file()]
    fetched = 0
    stop = threading.Event()  # set on failure or Ctrl-C: workers waiting to retry give up at once
    user_sleep = fetch_kw.pop("sleep", None)

    def sleep(seconds: float) -> None:
        """The backoff wait; it ends early, with an error, once the run is stopping."""
        if user_sleep is not None:
            user_sleep(seconds)
        else:
            stop.wait(seconds)
        if stop.is_set():
            raise DownloadError("stopped: the run is ending")

    with tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc=desc, unit="file", disable=not progress) as bar:
        with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
            futures = [pool.submit(fetch, url, dest, sleep=sleep, **fetch_kw) for url, dest in todo]
            try:
                for fut in as_completed(futures):
                    fetched += bool(fut.result())
                    bar.update(1)
            except BaseException:
                stop.set()
                for fut in futures:
                    fut.cancel()
                raise
    return fetched
