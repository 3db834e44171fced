"""``/v1/webhooks/secret``: the secret that signs the caller's webhook deliveries."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse

from ...models import WebhookSecret
from ...webhooks import tenant_secret
from ..deps import ServicesDep, owner_of

router = APIRouter(prefix="/v1/webhooks", tags=["webhooks"])

SIGNATURE = ("Standard Webhooks v1: webhook-signature is 'v1,' + base64(HMAC-SHA256(key, "
             "webhook-id + '.' + webhook-timestamp + '.' + body)), key = base64-decoded "
             "secret after 'whsec_'")


@router.get("/secret", operation_id="getWebhookSecret", name="getWebhookSecret",
            response_model=WebhookSecret)
async def webhook_secret(request: Request, services: ServicesDep) -> JSONResponse:
    """The secret that signs the caller's webhooks; verify each delivery with it.

    With API keys each key (tenant) has its own, derived from the server's webhook secret;
    without keys it is the server's. The operator rotates every secret by changing the
    ``webhook_secret`` setting (or deleting ``<data_dir>/webhook-secret``) and restarting.
    """
    secret = tenant_secret(services.webhooks.server_secret, owner_of(request))
    return JSONResponse({"secret": secret, "signature": SIGNATURE},
                        headers={"Cache-Control": "no-store"})
