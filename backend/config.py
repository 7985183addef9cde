"""The one settings object: every knob is a ``REHAB_*`` environment variable."""

from __future__ import annotations

import os
import socket
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_SECRET = "change-me-local-development-secret"


class Settings(BaseSettings):
    """Application settings (see README, "Configuration")."""

    model_config = SettingsConfigDict(env_prefix="REHAB_", extra="ignore")

    env: Literal["local", "test", "production"] = "local"
    data_dir: Path = Field(default=Path("var"), description="SQLite files, Huey queue, logs")
    database_url: str | None = Field(
        default=None, description="SQLAlchemy URL; default sqlite:///{data_dir}/rehab.db"
    )
    redis_url: str | None = Field(
        default=None, description="Set to scale out: RedisHuey queue and Redis Streams bus"
    )
    secret_key: str = DEFAULT_SECRET
    host: str = "127.0.0.1"
    port: int = 8000
    token_ttl_s: int = Field(default=12 * 3600, gt=0)
    cookie_secure: bool = False
    worker_threads: int = Field(default=2, ge=1, le=64, description="sessions per worker at once")
    start_worker: bool = Field(default=True, description="`rehab serve` starts a worker child")
    lease_s: float = Field(default=10.0, gt=0, description="session lease; renewed every ~1 s")
    viser_bind_host: str = Field(default="127.0.0.1", description="private address for viser")
    advertise_host: str = Field(
        default="",
        description="how the API reaches this worker's session processes; "
        "default: the bind host, or this machine's hostname when binding to 0.0.0.0",
    )
    worker_id: str = Field(default_factory=lambda: f"{socket.gethostname()}-{os.getpid()}")
    fhir_base: str = Field(
        default="https://rehab-station.invalid/fhir",
        description="base of the FHIR identifier systems and canonical URLs of this installation",
    )

    @model_validator(mode="after")
    def _refuse_weak_secret_in_production(self) -> Settings:
        if self.env == "production" and (
            self.secret_key == DEFAULT_SECRET or len(self.secret_key) < 32
        ):
            raise ValueError(
                "REHAB_SECRET_KEY must be set to a random value of at least 32 characters "
                "when REHAB_ENV=production"
            )
        return self

    @property
    def advertised_host(self) -> str:
        if self.advertise_host:
            return self.advertise_host
        if self.viser_bind_host in ("0.0.0.0", "::"):
            return socket.gethostname()
        return self.viser_bind_host

    @property
    def sqlalchemy_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'rehab.db').resolve()}"

    @property
    def is_sqlite(self) -> bool:
        return self.sqlalchemy_url.startswith("sqlite")

    @property
    def scaled(self) -> bool:
        return self.redis_url is not None


@lru_cache
def get_settings() -> Settings:
    settings = Settings()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    return settings
