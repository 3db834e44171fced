"""Webhooks: a job's end posted to its ``callback_url``, signed, retried, never lost.

- :mod:`.targets`: the ``webhook_allow`` allow-list (SSRF: names, networks, resolved
  addresses);
- :mod:`.signing`: Standard Webhooks signatures and the per-tenant secrets;
- :mod:`.outbox`: every statement on ``webhook_deliveries`` (rows written by
  :mod:`service.jobs` in the transaction that ends a job);
- :mod:`.sender`: the API process's thread that posts the outbox, with retries and
  back-off.
"""

from .sender import WebhookSender, backoff_s
from .signing import load_server_secret, sign, tenant_secret
from .targets import AllowList, Target, TargetRefused

__all__ = ["AllowList", "Target", "TargetRefused", "WebhookSender", "backoff_s",
           "load_server_secret", "sign", "tenant_secret"]
