"""Webhooks without a server: the allow-list's rules, signatures, secrets, back-off, outbox.

The allow-list is given a fake resolver, so that names resolving to public, private or mixed
addresses (a rebinding name) are checked without DNS. Signatures are checked against the
test vector of the Standard Webhooks reference libraries, and against hmac written here.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import random

import pytest
from pydantic import ValidationError

from service.core.config import Settings
from service.core.db import Database
from service.jobs import JobQueue, JobStatus
from service.webhooks import AllowList, TargetRefused, backoff_s, sign, tenant_secret
from service.webhooks.signing import load_server_secret
from tests.service_support.webhooks import expected_signature

DNS = {
    "hooks.example.com": ["93.184.216.34"],
    "a.plm.example.com": ["93.184.216.35", "2606:2800:220:1::1"],
    "internal.example.com": ["10.0.0.7"],
    "rebind.example.com": ["93.184.216.36", "127.0.0.1"],
    "metadata.example.com": ["169.254.169.254"],
    "loop.example.com": ["127.0.0.2"],
}


def resolve(host, port):
    if host not in DNS:
        raise OSError(f"unknown host {host}")
    return DNS[host]


def rule_of(allow: AllowList, url: str) -> str | None:
    try:
        allow.check(url, resolve=resolve)
    except TargetRefused as exc:
        return exc.rule
    return None


DEFAULT = AllowList.parse(Settings().webhook_allow)


@pytest.mark.parametrize(("url", "rule"), [
    ("http://127.0.0.1:9000/hook", None),
    ("http://127.5.6.7/", None),
    ("http://[::1]:9000/hook", None),
    ("http://loop.example.com/", None),  # every address is in an allowed network
    ("http://hooks.example.com/", "webhook_allow"),  # public, but not listed
    ("http://10.0.0.1/", "webhook_allow"),
    ("http://[::ffff:10.0.0.1]/", "webhook_allow"),  # mapped IPv4 is that IPv4
    ("http://[fe80::1]/", "webhook_allow"),
    ("http://0.0.0.0/", "webhook_allow"),
    ("http://rebind.example.com/", "webhook_allow"),  # one address outside is enough
    ("https://nowhere.example.com/", "resolve"),
    ("gopher://127.0.0.1/", "scheme"),
    ("file:///etc/passwd", "scheme"),
    ("http://me:secret@127.0.0.1/", "credentials"),
    ("http:///path-only", "host"),
    ("http://127.0.0.1:99999/", "host"),  # port out of range
])
def test_default_allows_this_machine_only(url, rule):
    assert rule_of(DEFAULT, url) == rule


def test_names_and_prefixes_open_public_addresses_only():
    allow = AllowList.parse(["hooks.example.com", "*.plm.example.com",
                             "internal.example.com", "https://metadata.example.com/ok/"])
    assert rule_of(allow, "https://hooks.example.com/x") is None
    assert rule_of(allow, "https://a.plm.example.com/x") is None
    assert rule_of(allow, "https://plm.example.com/x") == "resolve"  # not a sub-domain
    # A name never opens a private or link-local address...
    assert rule_of(allow, "http://internal.example.com/") == "webhook_allow"
    assert rule_of(allow, "https://metadata.example.com/ok/") == "webhook_allow"
    # ...nor a public name that also resolves to loopback.
    assert rule_of(AllowList.parse(["rebind.example.com"]), "http://rebind.example.com/") \
        == "webhook_allow"
    # A network entry does.
    with_net = AllowList.parse(["internal.example.com", "10.0.0.0/8"])
    assert rule_of(with_net, "http://internal.example.com/") is None
    # A URL prefix admits only URLs under it.
    prefix = AllowList.parse(["https://hooks.example.com/plm/"])
    assert rule_of(prefix, "https://hooks.example.com/plm/job") is None
    assert rule_of(prefix, "https://hooks.example.com/other") == "webhook_allow"
    assert rule_of(prefix, "http://hooks.example.com/plm/job") == "webhook_allow"


def test_the_checked_target_keeps_host_path_and_addresses():
    target = AllowList.parse(["*.plm.example.com"]).check(
        "https://a.plm.example.com:8443/hooks?tenant=7#frag", resolve=resolve)
    assert (target.scheme, target.host, target.port, target.path) == (
        "https", "a.plm.example.com", 8443, "/hooks?tenant=7")
    assert target.addresses == ("93.184.216.35", "2606:2800:220:1::1")


@pytest.mark.parametrize("entry", ["ftp://x/", "*.", "a b", "host/path", "http://"])
def test_a_bad_allow_list_entry_is_a_settings_error(entry):
    with pytest.raises(ValidationError, match="webhook_allow"):
        Settings(webhook_allow=[entry])


def test_allow_list_from_the_environment(monkeypatch):
    monkeypatch.setenv("FIXTURE_WEBHOOK_ALLOW", "10.0.0.0/8, hooks.example.com")
    assert Settings().webhook_allow == ["10.0.0.0/8", "hooks.example.com"]


def test_signature_matches_the_standard_webhooks_test_vector():
    # The vector of the Standard Webhooks reference libraries (standard-webhooks/libraries).
    secret = "whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw"
    body = b'{"test": 2432232314}'
    assert sign(secret, "msg_p5jXN8AQM9LWM0D4loKWxJek", 1614265330, body) == \
        "v1,g0hM9SsE+OTPJTGt/tmIKtSyZlE3uFJELVlNIOLJ1OE="
    assert expected_signature(secret, "msg_p5jXN8AQM9LWM0D4loKWxJek", "1614265330", body) == \
        "v1,g0hM9SsE+OTPJTGt/tmIKtSyZlE3uFJELVlNIOLJ1OE="


def test_tenant_secrets_are_derived_and_distinct():
    server = "whsec_" + base64.b64encode(bytes(range(32))).decode()
    assert tenant_secret(server, "") == server
    a, b = tenant_secret(server, "0123456789abcdef"), tenant_secret(server, "fedcba9876543210")
    key = hmac.new(bytes(range(32)), b"fixture-service webhook secret v1:0123456789abcdef",
                   hashlib.sha256).digest()
    assert a == "whsec_" + base64.b64encode(key).decode()
    assert a != b and a.startswith("whsec_")


def test_the_server_secret_is_made_once_and_kept(tmp_path):
    first = load_server_secret("", tmp_path)
    assert first.startswith("whsec_") and len(base64.b64decode(first[6:])) == 32
    assert (tmp_path / "webhook-secret").stat().st_mode & 0o777 == 0o600
    assert load_server_secret("", tmp_path) == first
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".webhook-secret")]
    configured = "whsec_" + base64.b64encode(b"k" * 32).decode()
    assert load_server_secret(configured, tmp_path) == configured
    for bad in ("k" * 40, "whsec_not base64!", "whsec_" + base64.b64encode(b"short").decode()):
        with pytest.raises(ValidationError, match="webhook_secret"):
            Settings(webhook_secret=bad)


def test_backoff_doubles_is_capped_and_jittered():
    rng = random.Random(7)
    for attempt in range(1, 15):
        nominal = min(60.0, 2.0 * 2 ** (attempt - 1))
        waits = [backoff_s(attempt, 2.0, 60.0, rng.random) for _ in range(200)]
        assert all(nominal / 2 <= w <= nominal for w in waits)
        assert max(waits) - min(waits) > nominal / 4  # really spread, not a constant
    assert backoff_s(1, 2.0, 60.0, lambda: 0.0) == 1.0
    assert backoff_s(20, 2.0, 60.0, lambda: 1.0) == 60.0


def _queue(tmp_path) -> JobQueue:
    db = Database(tmp_path / "t.sqlite3")
    db.migrate()
    db.connect().execute("INSERT INTO meshes (id, bytes, triangles, format, summary, "
                         "created_at) VALUES ('m', 1, 12, 'binary', '{}', 0)")
    db.connect().execute("INSERT INTO mesh_owners (mesh_id, owner, created_at) "
                         "VALUES ('m', 'o1', 0)")
    return JobQueue(db, queue_limit=10, public_base_url="https://fx.example/api/")


def _deliveries(queue):
    return [dict(zip(r.keys(), tuple(r), strict=True)) for r in queue.db.connect().execute(
        "SELECT * FROM webhook_deliveries ORDER BY created_at")]


def test_every_end_writes_one_delivery_with_the_end(tmp_path):
    queue = _queue(tmp_path)
    woken = []
    queue.on_webhook = lambda: woken.append(1)
    try:
        done, _ = queue.submit("m", {"seed": 1}, 10.0, owner="o1", callback_url="http://h/1")
        cancelled, _ = queue.submit("m", {}, 10.0, owner="o1", callback_url="http://h/2")
        exhausted, _ = queue.submit("m", {}, 10.0, owner="o1", callback_url="http://h/3")
        silent, _ = queue.submit("m", {}, 10.0, owner="o1")
        assert done.webhook["status"] == "waiting"
        assert queue.claim_next().id == done.id
        assert queue.finish(done.id, 1, JobStatus.succeeded, result_json='{"a":1}')
        assert not queue.finish(done.id, 1, JobStatus.failed)  # a late second end: nothing
        queue.cancel(cancelled.id, owner="o1")
        queue.cancel(cancelled.id, owner="o1")  # cancelling again changes nothing
        queue.claim_next()  # exhausted (silent stays queued: claims are one at a time)
        assert queue.recover(1, {"type": "x"}) == (0, 1)
        rows = _deliveries(queue)
        assert [(r["job_id"], r["event"], r["status"], r["owner"]) for r in rows] == [
            (done.id, "job.succeeded", "pending", "o1"),
            (cancelled.id, "job.cancelled", "pending", "o1"),
            (exhausted.id, "job.failed", "pending", "o1")]
        assert len(woken) == 3 and len({r["id"] for r in rows}) == 3
        payload = json.loads(rows[0]["payload"])
        assert payload["type"] == "job.succeeded"
        assert payload["data"]["result_url"] == f"https://fx.example/api/v1/jobs/{done.id}/result"
        assert payload["data"]["callback_url"] == "http://h/1"
        assert "result" not in payload["data"]
        got = queue.get(done.id, owner="o1").webhook
        assert got["status"] == "pending" and got["id"] == rows[0]["id"]
        assert queue.get(silent.id, owner="o1").webhook is None
        # A deleted job's pending delivery stays (its payload is in the row).
        queue.delete(cancelled.id, owner="o1")
        assert cancelled.id in {r["job_id"] for r in _deliveries(queue)}
    finally:
        queue.db.close()
