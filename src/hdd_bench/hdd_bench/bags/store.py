"""Output folders on an object store: ``--out s3://bucket/prefix``, or any fsspec URL, holds the
bags, ``summary.json`` and the report as a local folder would (``prefix/<run id>/...``).

A bench never writes into the store file by file as it runs.  A run's bag is written in a local
folder and uploaded whole when it is finalized, its ``metadata.yaml`` last: on the store a bag
whose ``metadata.yaml`` is there is a whole, finalized bag, and one without it is an upload that
stopped, which the bench treats as absent (a rerun uploads the same keys again).  The campaign
or population itself works in a local staging folder that mirrors the store (:meth:`OutputStore.pull`
downloads what is new there, :meth:`OutputStore.push` uploads what changed here and removes what
was moved away here), so the summary, the report and ``--resume`` read the same bags they read in
a local folder.

Credentials and the endpoint come from the environment, never from the code: for S3 through
s3fs (botocore) ``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY`` (``AWS_SESSION_TOKEN``),
``AWS_DEFAULT_REGION``, or a profile (``AWS_PROFILE``), and ``AWS_ENDPOINT_URL`` for a server other
than AWS's (MinIO, Ceph, a test server); any fsspec option as ``FSSPEC_<PROTOCOL>_<OPTION>``.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
import uuid
from pathlib import Path

from hdd_common.params import ConfigError

METADATA = "metadata.yaml"
# local artifacts of a staging folder, never uploaded (the lock of the folder, its disk reserve)
LOCAL_ONLY = frozenset({".hdd-bench.lock", ".hdd-bench.reserve"})
# the object that says a bench writes under a prefix (OutputStore.locked): never downloaded or uploaded
STORE_LOCK = ".hdd-bench.store-lock"
# a failed store call is retried this often by botocore before the bench reports the store as lost
S3_ATTEMPTS = 3
FIX = ("check the URL, that the bucket exists, and the credentials in the environment "
       "(AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, AWS_ENDPOINT_URL for a server other than AWS's)")


class StoreError(ConfigError):
    """The object store behind ``--out`` refused or stopped answering (its message names the store
    and what to do)."""


class StoreURL(str):
    """An output store's URL as the command lines print it: ``url / "summary.json"`` is its key's URL."""

    def __truediv__(self, other) -> "StoreURL":
        return StoreURL(f"{self.rstrip('/')}/{other}")

    @property
    def name(self) -> str:
        return self.rstrip("/").rsplit("/", 1)[-1]


def is_store_url(out) -> bool:
    """True if ``out`` names an object store (``s3://...``, any fsspec protocol but a local file)."""
    text = str(out)
    return "://" in text and not text.startswith("file://")


def output_path(out) -> Path | StoreURL:
    """``--out`` as the bench takes it: a :class:`StoreURL` for a store, else a local path."""
    return StoreURL(str(out).rstrip("/")) if is_store_url(out) else Path(out)


def _reason(exc: BaseException) -> str:
    """A store call's failure in a few words (botocore's error code where there is one)."""
    text = str(exc) or type(exc).__name__
    return text.splitlines()[0][:300]


class OutputStore:
    """The bags of an output folder on an object store (a URL fsspec opens).

    Parameters
    ----------
    url : str
        ``s3://bucket/prefix`` or any fsspec URL; the bags are ``url/<run id>/``.

    Attributes
    ----------
    synced : dict
        ``{relative key: (size [bytes], local mtime [ns])}`` of the files this object downloaded
        or uploaded into or from its staging folder: what :meth:`push` compares against.
    """

    def __init__(self, url: str):
        import logging

        import fsspec
        # a store that drops its connections leaves aiohttp's writer tasks (under s3fs) with an
        # exception the failing call has already raised to us as a StoreError; asyncio would print
        # each again, with a traceback, when the task is collected
        logging.getLogger("asyncio").setLevel(logging.CRITICAL)
        self.url = str(url).rstrip("/")
        protocol = fsspec.core.split_protocol(self.url)[0]
        options = {}
        if protocol in ("s3", "s3a"):
            # a stopped store fails the call after a few tries instead of botocore's many
            options = {"config_kwargs": {"retries": {"max_attempts": S3_ATTEMPTS, "mode": "standard"},
                                         "connect_timeout": 5, "read_timeout": 60}}
        try:
            self.fs, self.root = fsspec.core.url_to_fs(self.url, **options)
        except (ImportError, ValueError) as exc:
            raise StoreError(f"--out {self.url}: no filesystem for this URL ({_reason(exc)}); give s3://bucket/prefix "
                             "or another fsspec URL whose package is installed") from None
        self.root = self.root.rstrip("/")
        self.synced: dict[str, tuple[int, int]] = {}

    def __reduce__(self):             # Dask ships the URL, a worker opens its own connection
        return (OutputStore, (self.url,))

    def key(self, rel: str = "") -> str:
        return f"{self.root}/{rel}" if rel else self.root

    def lost(self, exc: BaseException, doing: str) -> StoreError:
        """The error saying that the store failed while ``doing``."""
        return StoreError(f"--out {self.url}: the store failed while {doing} ({_reason(exc)}); every run whose bag "
                          "reached the store is kept there whole; once it answers again, rerun the same command with "
                          "--resume to run the rest")

    # -- before anything runs ---------------------------------------------------------------------
    def check(self) -> None:
        """Refuse a store the bench cannot write to (no such bucket, bad credentials, no server):
        a probe object written and removed under the prefix."""
        probe = self.key(f".hdd-bench-write-probe-{os.getpid()}-{uuid.uuid4().hex[:8]}")
        try:
            self.fs.pipe_file(probe, b"probe")
            self.fs.rm_file(probe)
        except Exception as exc:  # fsspec backends raise their own types (botocore's, aiohttp's)
            raise StoreError(f"--out {self.url}: cannot write to the store ({_reason(exc)}); {FIX}") from None
        finally:
            self.fs.invalidate_cache()

    # -- what is on the store -----------------------------------------------------------------------
    def files(self) -> dict[str, int]:
        """``{relative key: size [bytes]}`` of every object under the prefix."""
        self.fs.invalidate_cache()
        try:
            found = self.fs.find(self.root, detail=True)
        except FileNotFoundError:
            return {}
        n = len(self.root) + 1
        return {k[n:]: int(v.get("size") or 0) for k, v in found.items()
                if k.startswith(self.root + "/") and v.get("type", "file") != "directory"}

    def finished_bags(self, files: dict[str, int] | None = None) -> set[str]:
        """The run bags on the store that are whole: those whose ``metadata.yaml`` is there."""
        files = self.files() if files is None else files
        return {k.split("/")[0] for k in files if k.count("/") == 1 and k.endswith("/" + METADATA)}

    def has_bag(self, run_id: str) -> bool:
        self.fs.invalidate_cache()
        return self.fs.exists(self.key(f"{run_id}/{METADATA}"))

    # -- moving bags --------------------------------------------------------------------------------
    def get_bag(self, run_id: str, local: Path) -> Path:
        """Download the bag ``run_id`` into ``local/<run id>`` (replacing what is there)."""
        target = Path(local) / run_id
        shutil.rmtree(target, ignore_errors=True)
        target.mkdir(parents=True)
        for rel in sorted(k for k in self.files() if k.startswith(run_id + "/")):
            dest = Path(local) / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            self.fs.get_file(self.key(rel), str(dest))
        return target

    def put_bag(self, bag: Path, run_id: str | None = None) -> None:
        """Upload the finalized bag folder ``bag`` to ``<run id>/`` (default: its name), its
        ``metadata.yaml`` last, so that the bag is whole on the store once that key is there."""
        run_id = run_id or Path(bag).name
        files = sorted(p for p in Path(bag).rglob("*") if p.is_file())
        files.sort(key=lambda p: p.name == METADATA)
        for p in files:
            self.fs.put_file(str(p), self.key(f"{run_id}/{p.relative_to(bag).as_posix()}"))

    def put_text(self, rel: str, text: str) -> None:
        self.fs.pipe_file(self.key(rel), text.encode())

    def get_text(self, rel: str) -> str | None:
        """The text of the object ``rel``, or None where there is none."""
        try:
            return self.fs.cat_file(self.key(rel)).decode()
        except FileNotFoundError:
            return None

    def remove(self, rel: str) -> None:
        with contextlib.suppress(FileNotFoundError):
            self.fs.rm_file(self.key(rel))

    # -- the staging folder -------------------------------------------------------------------------
    def pull(self, local: Path) -> list[str]:
        """Download into ``local`` what is on the store and not yet here: whole bags (a bag that
        appeared on the store replaces whatever this folder holds under its name: the store's was
        written by a run, this one by the bench's bookkeeping), and every other file.  An upload
        that stopped (a bag folder without ``metadata.yaml``) is left out.  Returns the keys
        downloaded."""
        local = Path(local)
        try:
            files = self.files()
            whole = self.finished_bags(files)
            got = []
            def new(rel):            # not downloaded or uploaded by this object, or changed since
                return rel not in self.synced or self.synced[rel][0] != files[rel]
            new_bags = {k.split("/")[0] for k in files if k.split("/")[0] in whole and new(k)}
            for rid in sorted(new_bags):
                shutil.rmtree(local / rid, ignore_errors=True)
                for rel in [r for r in self.synced if r.startswith(rid + "/")]:
                    del self.synced[rel]
            for rel, size in sorted(files.items()):
                top = rel.split("/")[0]
                if not new(rel) or rel.startswith(".hdd-bench-write-probe-") or rel == STORE_LOCK:
                    continue
                if "/" in rel and not top.startswith(".") and top not in whole and _bag_like(rel, files):
                    continue           # an upload that stopped before its metadata.yaml
                dest = local / rel
                dest.parent.mkdir(parents=True, exist_ok=True)
                self.fs.get_file(self.key(rel), str(dest))
                st = dest.stat()
                self.synced[rel] = (st.st_size, st.st_mtime_ns)
                got.append(rel)
        except StoreError:
            raise
        except Exception as exc:  # fsspec backends raise their own types
            raise self.lost(exc, "reading the runs' bags back") from None
        return got

    def push(self, local: Path) -> list[str]:
        """Make the store hold what ``local`` holds: upload the files new or changed here (a bag's
        ``metadata.yaml`` after its other files), then remove the keys this folder had and no
        longer has (a bag moved aside here).  Returns the keys uploaded."""
        local = Path(local)
        here = {}
        for p in local.rglob("*"):
            rel = p.relative_to(local).as_posix()
            if p.is_file() and rel.split("/")[0] not in LOCAL_ONLY and rel != STORE_LOCK:
                st = p.stat()
                here[rel] = (st.st_size, st.st_mtime_ns)
        changed = sorted((r for r, s in here.items() if self.synced.get(r) != s),
                         key=lambda r: (r.split("/")[0], r.endswith("/" + METADATA), r))
        gone = [r for r in self.synced if r not in here]
        try:
            # a bag replaced here loses its metadata.yaml on the store first: never whole with another's files
            for rel in changed:
                if rel.endswith("/" + METADATA) and rel in self.synced:
                    self.remove(rel)
            for rel in changed:
                self.fs.put_file(str(local / rel), self.key(rel))
                self.synced[rel] = here[rel]
            for rel in sorted(gone, key=lambda r: not r.endswith("/" + METADATA)):
                self.remove(rel)
                del self.synced[rel]
        except Exception as exc:  # fsspec backends raise their own types
            raise self.lost(exc, "writing the bench's records") from None
        finally:
            self.fs.invalidate_cache()
        return changed

    @contextlib.contextmanager
    def locked(self, what: str):
        """One bench at a time under this prefix: the object ``STORE_LOCK`` names the holder (host,
        process, ``what`` it runs, since when) while the body runs, and is removed after.

        A prefix another bench holds is refused (:class:`StoreError` naming the holder) before
        anything is written; one whose holder was a process of this host that is gone (killed)
        is taken over.  Two benches that start within the same moment could both write the
        object: each reads it back and the one whose token it does not hold refuses."""
        import json
        import socket
        host, token = socket.gethostname(), uuid.uuid4().hex
        key = self.key(STORE_LOCK)
        try:
            if self.fs.exists(key):
                held = self._lock_holder(key)
                if not (held.get("host") == host and held.get("pid") and not _alive(int(held["pid"]))):
                    raise self._locked_by(held)
            self.fs.pipe_file(key, json.dumps({"host": host, "pid": os.getpid(), "what": what, "token": token,
                                               "since": time.time()}).encode())
            self.fs.invalidate_cache()
            held = self._lock_holder(key)
        except StoreError:
            raise
        except Exception as exc:  # fsspec backends raise their own types
            raise self.lost(exc, "taking the prefix for this bench") from None
        if held.get("token") != token:
            raise self._locked_by(held)
        try:
            yield
        finally:
            try:
                self.fs.invalidate_cache()
                if self.fs.exists(key) and self._lock_holder(key).get("token") == token:
                    self.fs.rm_file(key)
            except Exception:  # the store gone: its lock names a process that is gone too, the next bench takes it
                pass

    def _lock_holder(self, key: str) -> dict:
        import json
        try:
            held = json.loads(self.fs.cat_file(key).decode())
        except (ValueError, UnicodeDecodeError):
            return {}
        return held if isinstance(held, dict) else {}

    def _locked_by(self, held: dict) -> StoreError:
        since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(held["since"])) if held.get("since") else "?"
        return StoreError(f"--out {self.url}: another bench is writing there ({held.get('what', '?')}, process "
                          f"{held.get('pid', '?')} on {held.get('host', '?')}, since {since}); wait for it to end or "
                          f"choose another prefix; if that process is gone, remove {self.url}/{STORE_LOCK}")

    @contextlib.contextmanager
    def staged(self):
        """A local staging folder holding what the store holds (after :meth:`check`), pushed back
        when the body ends without an exception, then removed.

        Yields
        ------
        Path
            The folder, named like the prefix's last part (a summary's header takes that name).
        """
        self.check()
        tmp = Path(tempfile.mkdtemp(prefix="hdd-bench-store-"))
        local = tmp / (self.root.rsplit("/", 1)[-1] or "store")
        local.mkdir()
        _STAGED[str(local.resolve())] = self
        try:
            self.pull(local)
            try:
                yield local
            except Exception as exc:
                # a refusal names the folder it saw: the store's URL is what the user gave
                if exc.args and isinstance(exc.args[0], str) and str(local) in exc.args[0]:
                    exc.args = (exc.args[0].replace(str(local), self.url), *exc.args[1:])
                raise
            self.push(local)
        finally:
            del _STAGED[str(local.resolve())]
            shutil.rmtree(tmp, ignore_errors=True)


# staging folder (resolved) -> the store it mirrors, while :meth:`OutputStore.staged` holds it
_STAGED: dict[str, OutputStore] = {}


def staged_store(folder) -> OutputStore | None:
    """The store that ``folder`` is the staging folder of (:meth:`OutputStore.staged`), or None: a
    population's tasks then write to the store, not to the folder."""
    try:
        return _STAGED.get(str(Path(folder).resolve()))
    except (OSError, TypeError):
        return None


def _alive(pid: int) -> bool:
    """True if process ``pid`` of this host exists."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _bag_like(rel: str, files: dict[str, int]) -> bool:
    """True if ``rel`` lies in a top-level folder that holds a ``.mcap`` (a bag being uploaded)."""
    top = rel.split("/")[0] + "/"
    return any(k.startswith(top) and k.endswith(".mcap") for k in files)


def output_store(out) -> OutputStore | None:
    """The :class:`OutputStore` of ``out`` if it names one (:func:`is_store_url`), else None."""
    return OutputStore(str(out)) if is_store_url(out) else None
