"""Serving stored files: held open from the handler on, with Range errors as problems.

Starlette's ``FileResponse`` opens its path only when the response is sent. A ``DELETE`` that
lands in between (a mesh download racing its own delete) then turns a 200 into a 500 or a cut
response. :class:`HeldFileResponse` opens the file in the handler instead: once open, the
bytes stay readable to the end even if the name is unlinked (POSIX), and a file that is
already gone is a clean 404 problem.
"""

from __future__ import annotations

import os
from contextlib import asynccontextmanager
from pathlib import Path

import anyio
import starlette
from starlette.datastructures import Headers
from starlette.requests import Request
from starlette.responses import FileResponse, MalformedRangeHeader, RangeNotSatisfiable

from ..core.problems import ProblemError
from .errors import problem_response

__all__ = ["OCTET_STREAM", "HeldFileResponse", "binary_media_type"]

OCTET_STREAM = "application/octet-stream"
#: Starlette 1.11 changed the private ``FileResponse._open_file`` (overridden below) to yield
#: the file with its ``os.stat_result``; 1.10 and earlier yield the file alone.
_OPEN_YIELDS_STAT = tuple(int(p) for p in starlette.__version__.split(".")[:2]) >= (1, 11)


def binary_media_type(accept: str | None, native: str) -> str:
    """``application/octet-stream`` when the client asks for it and not for ``native``.

    The spec offers every binary download as both (code generators return bytes only for
    octet-stream); the bytes are the same, only the announced type differs.
    """
    asked = {part.split(";", 1)[0].strip().lower() for part in (accept or "").split(",")}
    return OCTET_STREAM if OCTET_STREAM in asked and native not in asked else native

class HeldFileResponse(FileResponse):
    """A ``FileResponse`` over a file opened now; ETag, Last-Modified, Range as Starlette's.

    Parameters
    ----------
    path : Path
        The stored file.
    missing : ProblemError
        Raised (a 404 problem, say) when the file is not there any more.
    **kwargs
        As for ``FileResponse`` (``media_type``, ``filename``, ``headers``).
    """

    def __init__(self, path: Path, missing: ProblemError, **kwargs):
        try:
            self._file = open(path, "rb")  # noqa: SIM115 - closed after sending (or by GC)
        except (FileNotFoundError, NotADirectoryError):
            raise missing from None
        super().__init__(path, stat_result=os.fstat(self._file.fileno()), **kwargs)

    def close(self) -> None:
        """Let go of the file without sending it (the handler answers something else)."""
        self._file.close()

    @asynccontextmanager
    async def _open_file(self):
        # Every send path of FileResponse reads through this: hand it the held descriptor.
        held = anyio.wrap_file(self._file)
        yield (held, self.stat_result) if _OPEN_YIELDS_STAT else held

    async def __call__(self, scope, receive, send):
        try:
            scope = {**scope, "extensions": {k: v for k, v in scope.get("extensions", {}).items()
                                             if k != "http.response.pathsend"}}
            refused = self._range_problem(scope)
            if refused is not None:
                response = await problem_response(Request(scope), refused)
                await response(scope, receive, send)
                return
            await super().__call__(scope, receive, send)
        finally:
            self._file.close()

    def _range_problem(self, scope) -> ProblemError | None:
        """The problem of a malformed or unsatisfiable ``Range`` (Starlette answers text)."""
        http_range = Headers(scope=scope).get("range")
        if http_range is None or scope.get("method", "GET").upper() not in ("GET", "HEAD"):
            return None
        size = self.stat_result.st_size
        try:
            self._parse_range_header(http_range, size)
        except MalformedRangeHeader as exc:
            return ProblemError("bad-range", f"the Range header {http_range[:100]!r} is not "
                                f"valid: {exc.content}")
        except RangeNotSatisfiable:
            return ProblemError("range-not-satisfiable",
                                f"the Range header {http_range[:100]!r} asks for bytes outside "
                                f"the file's {size}", size=size,
                                headers={"Content-Range": f"bytes */{size}"})
        return None
