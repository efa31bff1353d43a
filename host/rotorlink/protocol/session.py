"""Session checks (SPEC.md section 3)."""

from __future__ import annotations

from rotorlink.protocol.catalogue import CATALOGUE_HASH, PROTOCOL_VERSION
from rotorlink.protocol.errors import CatalogueMismatch
from rotorlink.protocol.messages import HELLO

__all__ = ["check_hello"]


def check_hello(hello: HELLO) -> None:
    """Raise :class:`CatalogueMismatch` (naming both sides) unless ``hello`` matches us."""
    if hello.proto_version != PROTOCOL_VERSION or hello.catalogue_hash != CATALOGUE_HASH:
        raise CatalogueMismatch(PROTOCOL_VERSION, CATALOGUE_HASH, hello.proto_version,
                                hello.catalogue_hash)
