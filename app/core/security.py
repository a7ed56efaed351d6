"""Scoped API keys: parsing ``VALVE_LIFE_API_KEYS`` and matching a bearer key.

An entry is ``name:roles:secret`` with roles joined by ``+`` (``lab``, ``shop``,
``records``, ``admin``), or a bare secret, which is an admin key named
``key<n>`` (its position in the list, from 1). Keys are compared in constant
time (:func:`hmac.compare_digest`, every key every time) and never logged: a
:class:`ApiKey`'s ``repr`` hides its secret.
"""

from __future__ import annotations

import hmac
from collections.abc import Iterable
from dataclasses import dataclass, field

ROLES = ("lab", "shop", "records", "admin")
"""The roles a key can hold; ``admin`` may do everything."""

ROLE_DESCRIPTIONS = {
    "lab": "oil samples of valves and aircraft; voiding the samples it posted",
    "shop": "shop visits, measurements, voids of any record",
    "records": (
        "aircraft, valves, installations, removals, counters and counter imports, "
        "fluid events"
    ),
    "admin": "valve types, reading /audit, and everything",
}


@dataclass(frozen=True, slots=True)
class ApiKey:
    """One configured key: its name (who, in the audit trail) and roles."""

    name: str
    roles: frozenset[str]
    secret: bytes = field(repr=False)

    def allows(self, role: str) -> bool:
        """Whether this key may do what ``role`` may (admin may do everything)."""
        return role in self.roles or "admin" in self.roles


def parse_key(entry: str, position: int) -> ApiKey:
    """One ``VALVE_LIFE_API_KEYS`` entry as a key.

    Raises
    ------
    ValueError
        For a ``name:roles:secret`` entry with an empty part or an unknown role
        (the message never contains the secret).
    """
    parts = entry.split(":", 2)
    if len(parts) < 3:
        return ApiKey(f"key{position}", frozenset({"admin"}), entry.encode())
    name, roles_text, secret = (p.strip() for p in parts)
    roles = frozenset(r.strip() for r in roles_text.split("+") if r.strip())
    unknown = sorted(roles - set(ROLES))
    if not name or not secret or not roles or unknown:
        raise ValueError(
            f"VALVE_LIFE_API_KEYS entry {position} (name {name!r}) must be "
            f"name:roles:secret with roles from {'+'.join(ROLES)} joined by '+'"
            + (f"; unknown roles {unknown}" if unknown else "")
        )
    return ApiKey(name, roles, secret.encode())


def parse_keys(entries: Iterable[str]) -> tuple[ApiKey, ...]:
    """Every configured key (see :func:`parse_key`); names must be unique."""
    keys = tuple(parse_key(e, i) for i, e in enumerate(entries, start=1))
    names = [k.name for k in keys]
    if len(set(names)) != len(names):
        raise ValueError("VALVE_LIFE_API_KEYS: two keys have the same name")
    return keys


def match_key(authorization: str | None, keys: Iterable[ApiKey]) -> ApiKey | None:
    """The key a request's ``Authorization`` header value carries, or None.

    ``authorization`` is the raw header value (``"Bearer <secret>"``). Every
    configured key is compared, in constant time, whatever matches first.
    """
    if not authorization:
        return None
    scheme, _, token = authorization.partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        return None
    given = token.strip().encode()
    found: ApiKey | None = None
    for key in keys:
        if hmac.compare_digest(given, key.secret) and found is None:
            found = key
    return found


def authenticate(authorization: str | None, settings: object) -> ApiKey | None:
    """The key matching ``authorization`` among ``settings``' keys, or None.

    ``settings`` is a :class:`app.core.config.Settings` (its ``keys``).
    """
    keys: tuple[ApiKey, ...] = getattr(settings, "keys", ())
    return match_key(authorization, keys)
