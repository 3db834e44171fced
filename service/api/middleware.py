"""The request context: request id, caller, rate limit, JSON body limits and the access log.

One pure ASGI middleware (no background task per request, the body stream untouched for
uploads) does, for every HTTP request, in this order:

1. takes a sane incoming ``X-Request-ID`` or makes one, and echoes it on the response;
2. on ``/v1`` (and ``/metrics`` when ``metrics_require_key``) with keys configured, reads the
   key from ``Authorization: Bearer`` or ``X-API-Key``; ``401`` without a valid one, ``429``
   once a client address has failed too often (``auth_failure_rate_per_s``). A request with
   no key to a read-only route of one job (:data:`~service.core.viewlinks.VIEW_PATH`) may
   carry a view token instead (``?token=``, the job's ``view_url``): it speaks for the
   token's owner on that job only (``401`` bad or expired, ``403`` another job's);
3. spends a token of the caller's bucket; ``429`` with ``Retry-After`` when it is empty;
4. for request bodies other than the two STL uploads (``POST /v1/jobs``): refuses a body over
   ``max_json_bytes`` while reading it (``413``, before reading further), and a JSON body
   nested deeper than ``max_json_depth`` (``422``), before the framework parses it;
5. renders any exception the app lets through as a ``500`` problem (never a traceback);
6. writes one access-log line (method, path, status, duration, owner, request id).
"""

from __future__ import annotations

import json
import logging
import time

from starlette.datastructures import Headers, MutableHeaders
from starlette.requests import ClientDisconnect, Request
from starlette.responses import JSONResponse

from ..core.config import Settings
from ..core.problems import field_error, problem_body
from ..core.security import (
    KeyRing,
    TokenBucketLimiter,
    presented_key,
    request_id_var,
    sane_request_id,
)
from ..core.viewlinks import VIEW_PATH, VIEW_POST, TokenRefused

__all__ = ["RequestContextMiddleware"]

access_log = logging.getLogger("service.access")
log = logging.getLogger("service.errors")

PROBLEM_JSON = "application/problem+json"

#: Bodies read by the STL upload code itself (streamed to disk with their own limit).
_UPLOAD_ROUTES = frozenset({("POST", "/v1/meshes"), ("POST", "/v1/solve")})
_BODY_METHODS = frozenset({"POST", "PUT", "PATCH"})
_READ_METHODS = frozenset({"GET", "HEAD"})


def view_token(scope) -> str | None:
    """The ``token`` query parameter (the first one), or ``None``."""
    from urllib.parse import parse_qs

    query = scope.get("query_string", b"")
    if b"token=" not in query:
        return None
    values = parse_qs(query.decode("latin-1"), keep_blank_values=True).get("token")
    return values[0] if values else None


class _Refused(Exception):
    def __init__(self, status: int, code: str, detail: str, headers: dict | None = None,
                 **extensions):
        self.status, self.code, self.detail = status, code, detail
        self.headers = headers or {}
        self.extensions = extensions


def json_depth(value, limit: int) -> int:
    """Nesting depth of a parsed JSON value, counting stops past ``limit``."""
    depth, level = 0, [(value, 1)]
    while level:
        item, d = level.pop()
        if isinstance(item, dict | list):
            depth = max(depth, d)
            if depth > limit:
                return depth
            children = item.values() if isinstance(item, dict) else item
            level.extend((c, d + 1) for c in children if isinstance(c, dict | list))
    return depth


class RequestContextMiddleware:
    """See the module docstring."""

    def __init__(self, app, settings: Settings):
        self.app = app
        self.settings = settings
        self.keys = KeyRing(settings.api_key_hashes())
        self.limiter = TokenBucketLimiter(settings.rate_limit_per_s, settings.rate_limit_burst)
        # Failed key checks get a bucket of their own per client address, so a key cannot be
        # guessed at line rate (and a guesser cannot drain a real tenant's bucket).
        self.auth_failures = TokenBucketLimiter(settings.auth_failure_rate_per_s,
                                                settings.auth_failure_burst)

    def _protected(self, path: str) -> bool:
        if path == "/v1" or path.startswith("/v1/"):
            return True
        return path == "/metrics" and self.settings.metrics_require_key

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        request_id = sane_request_id(headers.get("x-request-id"))
        request_id_var.set(request_id)
        scope.setdefault("state", {})["request_id"] = request_id
        started = time.perf_counter()
        status = [0]
        owner_label = "-"

        async def send_with_id(message):
            if message["type"] == "http.response.start":
                status[0] = message["status"]
                MutableHeaders(scope=message)["X-Request-ID"] = request_id
            await send(message)

        try:
            path, method = scope["path"], scope["method"]
            owner = ""
            if self._protected(path):
                if self.keys.enabled:
                    key = presented_key(headers)
                    owner = self.keys.owner_of(key) if key is not None else None
                    token = view_token(scope) if key is None else None
                    if token is not None:
                        owner = self._token_owner(scope, token)
                        if owner is not None:
                            # Answers hand back this token, never a fresh one: a link must
                            # not be able to extend its own expiry.
                            scope["state"]["view_token"] = token
                    if owner is None:
                        client = (scope.get("client") or ("?",))[0]
                        wait = self.auth_failures.take("auth:" + client)
                        if wait > 0:
                            retry = self.auth_failures.retry_after(wait)
                            raise _Refused(
                                429, "rate-limited",
                                f"too many failed API-key checks from {client}: at most "
                                f"{self.auth_failures.rate:g} a second (bursts of "
                                f"{self.auth_failures.burst:g}); retry after {retry} s",
                                headers={"Retry-After": retry}, retry_after_s=int(retry))
                        raise _Refused(
                            401, "unauthorized",
                            "an API key is required: send 'Authorization: Bearer <key>' or "
                            "'X-API-Key: <key>'" if key is None else "the API key is not valid",
                            headers={"WWW-Authenticate": 'Bearer realm="fixture-service"'})
                owner_label = owner or "anonymous"
                bucket = owner if owner else "anon:" + (scope.get("client") or ("?",))[0]
                wait = self.limiter.take(bucket)
                if wait > 0:
                    retry = self.limiter.retry_after(wait)
                    raise _Refused(429, "rate-limited",
                                   f"too many requests: at most {self.limiter.rate:g} a second "
                                   f"(bursts of {self.limiter.burst:g}); retry after {retry} s",
                                   headers={"Retry-After": retry}, retry_after_s=int(retry))
            scope["state"]["owner"] = owner  # every store call takes it (deps.owner_of)
            if method in _BODY_METHODS and (method, path) not in _UPLOAD_ROUTES:
                receive = await self._buffered(headers, receive)
            await self._run(scope, receive, send_with_id)
        except ClientDisconnect:
            pass  # nobody is left to answer
        except _Refused as refused:
            body = problem_body(refused.code, refused.detail, status=refused.status,
                                **refused.extensions)
            body["instance"] = scope["path"]
            body["request_id"] = request_id
            response = JSONResponse(body, status_code=refused.status, headers=refused.headers,
                                    media_type=PROBLEM_JSON)
            await response(scope, receive, send_with_id)
        finally:
            access_log.info(
                "%s %s %s", scope.get("method"), scope.get("path"), status[0],
                extra={"method": scope.get("method"), "path": scope.get("path"),
                       "status": status[0], "owner": owner_label,
                       "duration_ms": round(1000 * (time.perf_counter() - started), 2),
                       "client": (scope.get("client") or ("-",))[0]})

    def _token_owner(self, scope, token: str) -> str | None:
        """The owner a view token speaks for here; ``None`` off its routes (a key is then
        needed as usual); :class:`_Refused` for a bad, expired or other job's token."""
        if scope["method"] in _READ_METHODS:
            match = VIEW_PATH.match(scope["path"])
        else:
            match = VIEW_POST.match(scope["path"]) if scope["method"] == "POST" else None
        if match is None:
            return None
        services = getattr(scope["app"].state, "services", None)
        signer = getattr(services, "view_signer", None)
        if signer is None:
            return None
        try:
            return signer.check(token, match["job"])
        except TokenRefused as refused:
            raise _Refused(refused.status, refused.code, refused.detail) from None

    async def _run(self, scope, receive, send) -> None:
        started = [False]

        async def tracking_send(message):
            if message["type"] == "http.response.start":
                started[0] = True
            await send(message)

        try:
            await self.app(scope, receive, tracking_send)
        except Exception as exc:
            if started[0]:
                raise
            # The handler registered for Exception would run in Starlette's outermost
            # middleware, outside this one; rendering here keeps the request id on it.
            from .errors import problem_response

            response = await problem_response(Request(scope), exc)
            await response(scope, receive, send)

    async def _buffered(self, headers: Headers, receive):
        """Read the whole (small) body under the limits; return a receive that replays it."""
        limit = self.settings.max_json_bytes
        too_large = _Refused(413, "payload-too-large",
                             f"the request body exceeds the limit of {limit} bytes "
                             f"(max_json_bytes)", headers={"Connection": "close"}, limit=limit)
        announced = headers.get("content-length")
        if announced is not None and announced.isdigit() and int(announced) > limit:
            raise too_large
        chunks, size, more = [], 0, True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                raise ClientDisconnect()
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > limit:
                raise too_large
            chunks.append(chunk)
            more = message.get("more_body", False)
        body = b"".join(chunks)
        media_type = headers.get("content-type", "").split(";")[0].strip().lower()
        if body and (media_type == "application/json" or media_type.endswith("+json")):
            depth_limit = self.settings.max_json_depth
            try:
                depth = json_depth(json.loads(body), depth_limit)
            except RecursionError:
                depth = depth_limit + 1
            except UnicodeDecodeError:
                raise _Refused(422, "validation-error", "the JSON body is not valid UTF-8",
                               errors=[field_error([], "not valid UTF-8 text")]) from None
            except ValueError:
                depth = 0  # not JSON: the framework's parser reports it with its position
            if depth > depth_limit:
                raise _Refused(422, "json-too-deep",
                               f"the JSON body is nested deeper than {depth_limit} levels "
                               f"(max_json_depth)", max_depth=depth_limit)
        sent = [False]

        async def replay():
            if not sent[0]:
                sent[0] = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        return replay
