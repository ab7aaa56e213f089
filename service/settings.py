"""The service's settings, read once from the environment (``SURGKB_*``).

Every field can be set as ``SURGKB_<FIELD>``, e.g. ``SURGKB_DECISION_TIMEOUT=0.5``
or ``SURGKB_BACKENDS=asp`` (a comma-separated list or a JSON list).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from service.reasoning import INLINE_BACKENDS

MIB = 1024 * 1024


def default_data_dir() -> Path:
    """``$XDG_DATA_HOME/surgkb``, else ``~/.local/share/surgkb``."""
    base = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(base) / "surgkb"


def _known(names: tuple[str, ...], field: str) -> tuple[str, ...]:
    """``names`` without repeats; ``ValueError`` naming ``field`` for an unknown backend."""
    from knowledge.backends import BACKENDS

    unknown = [name for name in names if name not in BACKENDS]
    if unknown:
        raise ValueError(f"{field} must be among {sorted(BACKENDS)}, got {unknown}")
    return tuple(dict.fromkeys(names))


class Settings(BaseSettings):
    """Configuration of one service instance."""

    model_config = SettingsConfigDict(env_prefix="SURGKB_", extra="ignore")

    host: str = Field("127.0.0.1", description="interface `surgkb serve` binds (loopback)")
    port: int = Field(8000, ge=0, le=65535, description="TCP port of `surgkb serve`")
    data_dir: Path = Field(default_factory=default_data_dir, description="folder of the database")
    db: Path | None = Field(None, description="SQLite file; default `<data_dir>/surgkb.sqlite3`")
    backends: Annotated[tuple[str, ...], NoDecode] = Field(
        ("asp", "owl"), description="reasoning backends this instance serves"
    )
    inline_backends: Annotated[tuple[str, ...], NoDecode] = Field(
        INLINE_BACKENDS,
        description="backends that decide on the calling thread (the event loop) instead of "
        "their own: only fast ones, since a decision holds the loop until it ends (at its "
        "deadline at the latest); empty for none",
    )
    owl_mode: Literal["warm", "cold"] = Field("warm", description="`owl` backend mode")
    decision_timeout: float = Field(2.0, gt=0, description="deadline of one decision, seconds")
    retry_budget: int = Field(3, ge=1, description="consecutive failures of one action -> hold")
    max_body_bytes: int = Field(MIB, ge=1024, description="larger request bodies get 413")
    token: SecretStr | None = Field(None, description="when set, /v1/* needs this bearer token")
    log_level: str = Field("INFO", description="level of the JSON logs")

    @field_validator("token", mode="before")
    @classmethod
    def _empty_token_is_none(cls, value: object) -> object:
        # `SURGKB_TOKEN=` (as compose passes an unset variable) means "no auth".
        return None if value == "" else value

    @field_validator("backends", "inline_backends", mode="before")
    @classmethod
    def _split_backends(cls, value: object) -> object:
        if isinstance(value, str):
            text = value.strip()
            if text.startswith("["):
                return tuple(json.loads(text))
            return tuple(part.strip() for part in text.split(",") if part.strip())
        return value

    @field_validator("backends")
    @classmethod
    def _some_backends(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        if not value:
            raise ValueError("backends must name at least one backend")
        return _known(value, "backends")

    @field_validator("inline_backends")
    @classmethod
    def _known_inline_backends(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        return _known(value, "inline_backends")

    @property
    def db_path(self) -> Path:
        """The SQLite file this instance uses."""
        return self.db if self.db is not None else self.data_dir / "surgkb.sqlite3"

    def backend_options(self, name: str) -> dict:
        """Keyword options for ``create_backend(name, **options)``."""
        return {"mode": self.owl_mode} if name == "owl" else {}
