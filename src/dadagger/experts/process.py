"""An expert in a child process: loaded and called there, and killed (its whole process group)
when it takes longer than the timeout or dies, so a stuck expert stops the run for real.

One child serves a whole run, one request per batch. Messages are a JSON header plus raw array
bytes: neither side unpickles anything the other sends.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import struct
import subprocess
import sys
import time
import weakref
from typing import Any

import numpy as np

from dadagger.children import die_with_parent
from dadagger.errors import UserError

_LENGTH = struct.Struct("<Q")


class ExpertProcess:
    """``expert(inputs)`` answered by ``load_expert(spec)`` running in a child process.

    Examples:
        >>> expert = ExpertProcess("point-mass", timeout=60)
        >>> expert(np.zeros((3, 2), np.float32)).shape
        (3, 2)
        >>> expert.close()
    """

    def __init__(
        self, spec: str, *, timeout: float, threads: int = 1, trust_pickle: bool = False
    ) -> None:
        self.spec, self.timeout = spec, timeout
        req_r, self._req = os.pipe()
        self._resp, resp_w = os.pipe()
        env = os.environ | {name: str(threads) for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
        try:
            self._proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "dadagger.experts.process",
                    str(req_r),
                    str(resp_w),
                    str(os.getpid()),
                ],
                pass_fds=(req_r, resp_w),
                stdin=subprocess.DEVNULL,
                start_new_session=True,
                env=env,
            )
        finally:
            os.close(req_r)
            os.close(resp_w)
        self.pid = self._proc.pid
        self._closer = weakref.finalize(self, _stop, self._proc, self._req, self._resp)
        self._ready: dict[str, Any] | None = None
        # loading starts now and overlaps whatever the caller does next (making envs)
        self._send(
            {
                "op": "load",
                "spec": spec,
                "trust_pickle": trust_pickle,
                "threads": threads,
                "sys_path": sys.path,
            }
        )

    @property
    def uses_privileged(self) -> bool:
        return bool(self._loaded()["uses_privileged"])

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        self._loaded()
        batch = np.ascontiguousarray(inputs)
        if batch.dtype.kind not in "biuf":
            raise UserError(
                f"--expert {self.spec}: cannot send inputs of dtype {batch.dtype} to the expert"
            )
        self._send(
            {"op": "call", "dtype": batch.dtype.str, "shape": list(batch.shape)}, batch.tobytes()
        )
        header, payload = self._receive(f"labelling {len(batch)} inputs")
        return np.frombuffer(bytearray(payload), dtype=np.dtype(header["dtype"])).reshape(
            header["shape"]
        )

    def close(self) -> None:
        """Stop the child (it also stops by itself when this process dies)."""
        self._closer()

    def __enter__(self) -> ExpertProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _loaded(self) -> dict[str, Any]:
        if self._ready is None:
            self._ready, _ = self._receive("loading")
        return self._ready

    def _send(self, header: dict[str, Any], payload: bytes = b"") -> None:
        self._check_open()
        head = json.dumps({**header, "nbytes": len(payload)}).encode()
        try:
            _write_all(self._req, _LENGTH.pack(len(head)) + head)
            _write_all(self._req, payload)
        except OSError:  # BrokenPipeError: the child is gone
            raise self._died("loading" if header["op"] == "load" else "receiving a batch") from None

    def _check_open(self) -> None:
        # after close() the pipes' numbers may belong to other files: never touch them again
        if not self._closer.alive:
            raise UserError(f"--expert {self.spec}: its process was stopped earlier")

    def _receive(self, doing: str) -> tuple[dict[str, Any], bytes]:
        self._check_open()
        deadline = time.monotonic() + self.timeout
        try:
            (size,) = _LENGTH.unpack(_read_exact(self._resp, _LENGTH.size, deadline))
            header = json.loads(_read_exact(self._resp, size, deadline))
            payload = _read_exact(self._resp, header["nbytes"], deadline)
        except TimeoutError:
            self.close()
            raise UserError(
                f"--expert {self.spec}: no answer within {self.timeout:g} s (expert_timeout) "
                f"while {doing}; its process {self.pid} was killed"
            ) from None
        except EOFError:
            raise self._died(doing) from None
        if not header["ok"]:
            if header.get("user_error"):  # e.g. load_sb3's "PATH: no such ... file"
                text = header["error"]
                raise UserError(
                    text if text.startswith("--expert") else f"--expert {self.spec}: {text}"
                )
            raise UserError(f"--expert {self.spec}: raised {header['error']}")
        return header, payload

    def _died(self, doing: str) -> UserError:
        try:
            code = self._proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            code = None
        self.close()
        how = (
            "did not exit"
            if code is None
            else f"killed by {signal.Signals(-code).name}"
            if code < 0
            else f"exit code {code}"
        )
        return UserError(f"--expert {self.spec}: the expert's process died ({how}) while {doing}")


def _stop(proc: subprocess.Popen, *fds: int) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the group: whatever the expert started dies too
        except (ProcessLookupError, PermissionError):
            proc.kill()
        proc.wait()
    for fd in fds:
        with contextlib.suppress(OSError):
            os.close(fd)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


def _read_exact(fd: int, n: int, deadline: float | None) -> bytes:
    chunks, left = [], n
    while left:
        if deadline is not None:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not select.select([fd], [], [], remaining)[0]:
                raise TimeoutError
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            raise EOFError
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


# --- the child ------------------------------------------------------------------------------


def _serve(req: int, resp: int) -> None:
    expert = None
    while True:
        try:
            (size,) = _LENGTH.unpack(_read_exact(req, _LENGTH.size, None))
            header = json.loads(_read_exact(req, size, None))
            payload = _read_exact(req, header["nbytes"], None)
        except EOFError:  # the parent closed the pipe or died
            return
        try:
            if header["op"] == "load":
                expert = _load(header)
                _reply(
                    resp,
                    {
                        "ok": True,
                        "uses_privileged": bool(getattr(expert, "uses_privileged", False)),
                    },
                )
            else:
                if expert is None:
                    raise RuntimeError("asked before the expert was loaded")
                inputs = np.frombuffer(bytearray(payload), dtype=np.dtype(header["dtype"])).reshape(
                    header["shape"]
                )
                actions = np.ascontiguousarray(np.asarray(expert(inputs)))
                if actions.dtype.kind not in "biuf":
                    raise TypeError(f"returned actions of dtype {actions.dtype}, not numbers")
                _reply(
                    resp,
                    {"ok": True, "dtype": actions.dtype.str, "shape": list(actions.shape)},
                    actions.tobytes(),
                )
        except UserError as exc:
            _reply(resp, {"ok": False, "error": str(exc), "user_error": True})
        except (
            Exception
        ) as exc:  # the expert's own failure: reported with its name, the child lives on
            _reply(resp, {"ok": False, "error": f"{type(exc).__name__}: {exc}"})


def _load(header: dict[str, Any]) -> Any:
    sys.path[:0] = [p for p in header["sys_path"] if p not in sys.path]
    from dadagger.experts import load_expert

    expert = load_expert(header["spec"], trust_pickle=header["trust_pickle"])
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(header["threads"])
    return expert


def _reply(resp: int, header: dict[str, Any], payload: bytes = b"") -> None:
    head = json.dumps({**header, "nbytes": len(payload)}).encode()
    _write_all(resp, _LENGTH.pack(len(head)) + head)
    _write_all(resp, payload)


if __name__ == "__main__":
    die_with_parent(int(sys.argv[3]))
    with contextlib.suppress(BrokenPipeError):  # the parent went away mid-answer
        _serve(int(sys.argv[1]), int(sys.argv[2]))
