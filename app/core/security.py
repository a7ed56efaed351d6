"""Bearer-key matching, in one place for the middleware and the route checks."""

from __future__ import annotations

import hmac

from app.core.config import Settings


def bearer_token(authorization_header: str | None) -> str | None:
    """The token of ``Authorization: Bearer <token>``, or None."""
    scheme, _, token = (authorization_header or "").partition(" ")
    token = token.strip()
    if scheme.lower() != "bearer" or not token:
        return None
    return token


def match_key(settings: Settings, authorization_header: str | None) -> bool:
    """Whether the header carries one of the configured keys.

    Only validity: what a key may do (its roles, when keys carry them) is the
    route's concern. Compared in constant time. With no keys configured nothing
    matches (the caller decides that an open service needs none).

    Parameters
    ----------
    settings : Settings
        ``api_keys`` are the valid keys.
    authorization_header : str or None
        The request's ``Authorization`` header.
    """
    token = bearer_token(authorization_header)
    if token is None:
        return False
    given = token.encode()
    found = False
    for key in settings.api_keys:
        # Every key is compared (no early exit), so timing says nothing.
        found |= hmac.compare_digest(given, key.encode())
    return found
