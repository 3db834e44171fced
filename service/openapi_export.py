"""Write the app's OpenAPI document: ``python -m service.openapi_export openapi/openapi.json``.

``make openapi`` runs this; ``tests/test_service_openapi.py`` fails when the committed file
differs from what the app generates. The output is deterministic (sorted keys, fixed
indentation) so that diffs show real API changes only.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .core.config import Settings
from .main import create_app

__all__ = ["openapi_text", "main"]


def openapi_text() -> str:
    """The OpenAPI document as the text committed to ``openapi/openapi.json``."""
    # Settings are passed explicitly so that no environment variable changes the document.
    spec = create_app(Settings(_env_file=None)).openapi()
    return json.dumps(spec, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m service.openapi_export PATH", file=sys.stderr)
        return 2
    path = Path(args[0])
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(openapi_text(), encoding="utf-8")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
