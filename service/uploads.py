"""Reading an upload off the wire: streamed to a temporary file, hashed and size-limited.

Two encodings reach the same result. A raw body (``curl --data-binary @part.stl``) is copied
as it arrives; a ``multipart/form-data`` body is fed through python-multipart's push parser,
so that the file part is written to disk chunk by chunk instead of being spooled by the
framework first. Either way the size limit is enforced while reading: a ``Content-Length``
that announces too much is refused before the first byte is read, and a body that runs over
is refused as soon as it does (``413``), without reading the rest.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from python_multipart.exceptions import FormParserError
from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.requests import Request

from fixture_core.formats import MEDIA_TYPES

from .core.problems import ProblemError, field_error, validation_problem

__all__ = ["RAW_STL_TYPES", "RAW_TYPES", "ReceivedFile", "receive_upload"]

#: Media types accepted as a raw STL body. curl sends application/x-www-form-urlencoded for
#: ``--data-binary`` unless told otherwise; STL bytes are never a form, so that type is taken
#: as raw bytes too, which makes the plain curl command work.
RAW_STL_TYPES = frozenset(
    {
        "model/stl",
        "model/x.stl-binary",
        "model/x.stl-ascii",
        "application/sla",
        "application/vnd.ms-pki.stl",
        "application/octet-stream",
        "application/x-www-form-urlencoded",
    }
)
#: Every raw body type: STL's and those of the other formats (STEP, OBJ, PLY, 3MF, GLB),
#: whose names the format detection of ``fixture_core.formats`` reads.
RAW_TYPES = RAW_STL_TYPES | frozenset(MEDIA_TYPES)

#: Room for the non-file multipart fields (``params``, ``units``) and the part headers.
_FORM_OVERHEAD = 1024 * 1024
_COPY_CHUNK = 1024 * 1024
#: Longest multipart boundary accepted: RFC 2046's 70, with room for clients that exceed it.
MAX_BOUNDARY = 200


@dataclass
class ReceivedFile:
    """An upload on disk, not yet validated as STL.

    The caller owns ``path`` (a temporary file under the data directory) and must either
    move it into the store or call :meth:`discard`.
    """

    path: Path
    sha256: str
    size: int
    filename: str | None = None
    fields: dict[str, str] = field(default_factory=dict)
    media_type: str | None = None
    #: The mesh id (``service.storage.mesh_id_of``): the SHA-256 unless a STEP tolerance
    #: was given.
    mesh_id: str = ""
    #: STEP tessellation tolerance (linear deflection, file units), from the query or form.
    tolerance: float | None = None

    def __post_init__(self):
        self.mesh_id = self.mesh_id or self.sha256

    @property
    def tessellation_path(self) -> Path:
        """Where the inspection writes a non-STL upload's tessellation."""
        return Path(os.fspath(self.path) + ".tess.npz")

    def discard(self) -> None:
        for path in (self.path, self.tessellation_path,
                     Path(os.fspath(self.path) + ".tess.stl")):
            try:
                os.unlink(path)
            except OSError:
                pass  # gone already, or a read-only disk (which the start-up sweep retries)


class _Sink:
    """A temporary file that hashes what it is given and stops at ``limit`` bytes."""

    def __init__(self, tmp_dir: Path, limit: int):
        fd, name = tempfile.mkstemp(prefix="upload-", suffix=".part", dir=tmp_dir)
        # Unbuffered: a full disk fails the write() that hits it, never a later close().
        self.file = os.fdopen(fd, "wb", buffering=0)
        self.path = Path(name)
        self.limit = limit
        self.size = 0
        self.hash = hashlib.sha256()

    def write(self, chunk: bytes) -> None:
        self.size += len(chunk)
        if self.size > self.limit:
            raise _too_large(self.limit)
        self.hash.update(chunk)
        # Page-cache writes of request-sized chunks take microseconds; doing them inline
        # keeps the copy simple without holding the event loop noticeably.
        view = memoryview(chunk)
        while view:
            view = view[self.file.write(view):]

    def finish(self, filename: str | None, fields: dict[str, str],
               media_type: str | None = None) -> ReceivedFile:
        try:
            self.file.close()
        except BaseException:
            self.abort()
            raise
        return ReceivedFile(self.path, self.hash.hexdigest(), self.size, filename, fields,
                            media_type)

    def abort(self) -> None:
        try:
            self.file.close()
        except OSError:
            pass  # the disk that failed the write may fail the close too
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass


def _too_large(limit: int) -> ProblemError:
    # Connection: close, because the rest of the body is never read.
    return ProblemError(
        "payload-too-large",
        f"the upload exceeds the limit of {limit} bytes",
        headers={"Connection": "close"},
        limit=limit,
    )


def _announced_length(request: Request) -> int | None:
    value = request.headers.get("content-length")
    try:
        return int(value) if value is not None else None
    except ValueError:
        return None


async def receive_upload(
    request: Request,
    tmp_dir: Path,
    max_bytes: int,
    *,
    form_fields: frozenset[str] = frozenset({"units"}),
    max_parts: int = 8,
) -> ReceivedFile:
    """Stream the request's file (raw body or multipart field ``file``) to a temporary file.

    The file may be STL, STEP, OBJ, PLY, 3MF or GLB; it is not read here (the inspection
    does that), only its media type (raw) or file name (multipart) is kept as a hint.

    Parameters
    ----------
    request : Request
    tmp_dir : Path
        Directory for the temporary file (on the same filesystem as the blob store).
    max_bytes : int
        Largest accepted file.
    form_fields : frozenset of str
        Non-file multipart fields that are accepted (anything else is a 422).
    max_parts : int
        Most parts in a multipart body (a 422 beyond).

    Raises
    ------
    ProblemError
        ``payload-too-large`` (413), ``unsupported-media-type`` (415), ``bad-request`` (400)
        or ``validation-error`` (422: no ``file`` part, unknown field).
    """
    media_type, options = parse_options_header(request.headers.get("content-type", ""))
    media_type = media_type.decode("latin-1").lower()
    announced = _announced_length(request)
    if media_type == "multipart/form-data":
        if announced is not None and announced > max_bytes + _FORM_OVERHEAD:
            raise _too_large(max_bytes)
        boundary = options.get(b"boundary")
        if not boundary:
            raise ProblemError("bad-request", "multipart/form-data without a boundary")
        if len(boundary) > MAX_BOUNDARY:
            # RFC 2046 allows 1 to 70 characters; the parser itself refuses more than 256.
            raise ProblemError("bad-request",
                               f"the multipart boundary is {len(boundary)} characters long; "
                               f"at most {MAX_BOUNDARY} are allowed (RFC 2046: 70)")
        return await _receive_multipart(request, boundary, tmp_dir, max_bytes, form_fields,
                                        max_parts)
    if media_type in RAW_TYPES or not media_type:
        if announced is not None and announced > max_bytes:
            raise _too_large(max_bytes)
        sink = _Sink(tmp_dir, max_bytes)
        try:
            async for chunk in request.stream():
                sink.write(chunk)
        except BaseException:
            sink.abort()
            raise
        return sink.finish(None, {}, media_type or None)
    raise ProblemError(
        "unsupported-media-type",
        f"Content-Type {media_type or '(none)'!r} is not accepted; send multipart/form-data "
        f"with a 'file' field or a raw body as model/stl, model/step, model/obj, model/ply, "
        f"model/3mf, model/gltf-binary or application/octet-stream",
        accepted=["multipart/form-data", *sorted(RAW_TYPES)],
    )


class _FormReader:
    """python-multipart callbacks: the ``file`` part goes to a sink, small fields to memory."""

    def __init__(self, sink: _Sink, form_fields: frozenset[str], max_parts: int = 8):
        self.sink = sink
        self.max_parts = max_parts
        self.parts = 0
        self.form_fields = form_fields
        self.fields: dict[str, str] = {}
        self.filename: str | None = None
        self.got_file = False
        self._header_name = b""
        self._header_value = b""
        self._disposition = b""
        self._content_type = b""
        self._name = ""
        self._buffer = bytearray()
        self._into_file = False
        self._content_type = b""
        self.media_type: str | None = None
        self.problem: ProblemError | None = None

    def callbacks(self) -> dict:
        return {
            "on_part_begin": self._part_begin,
            "on_part_data": self._part_data,
            "on_part_end": self._part_end,
            "on_header_field": self._header_field,
            "on_header_value": self._header_val,
            "on_header_end": self._header_end,
            "on_headers_finished": self._headers_finished,
        }

    def _part_begin(self) -> None:
        self.parts += 1
        if self.parts > self.max_parts:
            raise _field_problem("(form)", f"more than {self.max_parts} parts in the multipart "
                                           f"body (max_form_fields)")
        self._disposition = b""
        self._content_type = b""
        self._name = ""
        self._buffer = bytearray()
        self._into_file = False

    def _header_field(self, data: bytes, start: int, end: int) -> None:
        self._header_name += data[start:end]

    def _header_val(self, data: bytes, start: int, end: int) -> None:
        self._header_value += data[start:end]

    def _header_end(self) -> None:
        if self._header_name.lower() == b"content-disposition":
            self._disposition = self._header_value
        elif self._header_name.lower() == b"content-type":
            self._content_type = self._header_value
        self._header_name = b""
        self._header_value = b""

    def _headers_finished(self) -> None:
        _, options = parse_options_header(self._disposition)
        self._name = options.get(b"name", b"").decode("utf-8", "replace")
        if self._name == "file":
            if self.got_file:
                raise _field_problem("file", "only one 'file' part is accepted")
            self.got_file = True
            self._into_file = True
            raw_name = options.get(b"filename")
            self.filename = clean_filename(raw_name) if raw_name else None
            kind = parse_options_header(self._content_type)[0].decode("latin-1").lower()
            self.media_type = kind or None
        elif self._name in self.fields:
            raise _field_problem(self._name, "this form field is given twice")
        elif self._name not in self.form_fields:
            allowed = ", ".join(sorted({"file", *self.form_fields}))
            raise _field_problem(self._name or "(unnamed)", f"unknown form field; use {allowed}")

    def _part_data(self, data: bytes, start: int, end: int) -> None:
        if self._into_file:
            self.sink.write(data[start:end])
            return
        self._buffer += data[start:end]
        if len(self._buffer) > _FORM_OVERHEAD:
            raise _field_problem(self._name, f"form field larger than {_FORM_OVERHEAD} bytes")

    def _part_end(self) -> None:
        if not self._into_file:
            self.fields[self._name] = self._buffer.decode("utf-8", "replace")


#: Longest stored file name, in UTF-8 bytes (the common file-system limit).
MAX_FILENAME_BYTES = 255


def clean_filename(raw: bytes) -> str | None:
    """The base name of a client's file name; ``422`` when overlong or with control codes.

    The name is metadata only (never used to build a path), but it is echoed in JSON and in
    ``Content-Disposition``, so it is kept printable and short. Directories are dropped:
    ``C:\\parts\\a.stl`` and ``../../a.stl`` are both ``a.stl``.
    """
    try:
        name = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise _field_problem("file", "the file name is not valid UTF-8") from None
    name = name.replace("\\", "/").rsplit("/", 1)[-1].strip()
    if any(ord(c) < 32 or ord(c) == 127 for c in name):
        raise _field_problem("file", "the file name contains control characters")
    if len(name.encode()) > MAX_FILENAME_BYTES:
        raise _field_problem("file", f"the file name is longer than {MAX_FILENAME_BYTES} bytes")
    return name or None


def _field_problem(name: str, detail: str) -> ProblemError:
    return validation_problem([field_error([name], detail, location="form")])


async def _receive_multipart(
    request: Request, boundary: bytes, tmp_dir: Path, max_bytes: int, form_fields: frozenset[str],
    max_parts: int = 8,
) -> ReceivedFile:
    sink = _Sink(tmp_dir, max_bytes)
    reader = _FormReader(sink, form_fields, max_parts)
    # No max_size for the parser: it truncates silently. The sink limits the file part and
    # the loop below the whole body.
    parser = MultipartParser(boundary, reader.callbacks())
    limit = max_bytes + _FORM_OVERHEAD
    received = 0
    try:
        try:
            async for chunk in request.stream():
                received += len(chunk)
                if received > limit:
                    raise _too_large(max_bytes)
                parser.write(chunk)
            parser.finalize()
        except FormParserError as exc:
            raise ProblemError("bad-request", f"malformed multipart body: {exc}") from None
        if not reader.got_file:
            raise _field_problem("file", "a multipart upload needs a 'file' part with the "
                                         "mesh or STEP file")
    except BaseException:
        sink.abort()
        raise
    return sink.finish(reader.filename, reader.fields, reader.media_type)
