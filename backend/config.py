"""The one settings object: every knob is a ``REHAB_*`` environment variable."""

from __future__ import annotations

import ipaddress
import os
import socket
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_SECRET = "change-me-local-development-secret"
DEFAULT_AUDIT_KEY = "change-me-local-development-audit-key"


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
    # -- the control gateway (README, "Safety": the e-stop's own process)
    control_gateway: bool = Field(
        default=True, description="`rehab serve` / `rehab api` start the control gateway child"
    )
    control_port: int | None = Field(
        default=None, ge=1, le=65535, description="the control gateway's port; default port + 1"
    )
    control_origins: str = Field(
        default="",
        description="comma-separated dashboard origins the gateway admits (CORS); "
        "default the API's own address",
    )
    control_public_url: str = Field(
        default="",
        description="the gateway's address as the browser sees it (behind a proxy); "
        "default the dashboard's host with the control port",
    )
    token_ttl_s: int = Field(default=12 * 3600, gt=0)
    cookie_secure: bool = False
    #: the live-session capacity of a quiet 2-core machine in the good ``rehab bench`` runs (4
    #: live exo3d_fes sessions with viewers keep p99 tick lateness under 10 % of the period, 6
    #: do not); two other runs had late ticks at 1-2 sessions (README, "Benchmarks")
    worker_threads: int = Field(default=4, ge=1, le=64, description="sessions per worker at once")
    study_sessions_per_worker: int = Field(default=1, ge=1, le=64, description="study sessions")
    start_worker: bool = Field(default=True, description="`rehab serve` starts a worker child")
    lease_s: float = Field(default=10.0, gt=0, description="session lease; renewed every ~1 s")
    viser_bind_host: str = Field(default="127.0.0.1", description="private address for viser")
    advertise_host: str = Field(
        default="",
        description="how the API reaches this worker's session processes; "
        "default: the bind host, or this machine's hostname when binding to 0.0.0.0",
    )
    worker_id: str = Field(default_factory=lambda: f"{socket.gethostname()}-{os.getpid()}")
    # -- logs and metrics
    log_level: str = Field(default="INFO", description="root log level (JSON lines on stderr)")
    log_format: Literal["json", "text"] = Field(default="json", description="json or text")
    worker_metrics_port: int = Field(
        default=0,
        ge=0,
        le=65535,
        description="a worker serves Prometheus metrics on this port (0: off)",
    )
    worker_metrics_host: str = Field(default="127.0.0.1", description="bind host of that port")
    # -- login limits (README, "Login limits")
    trusted_proxies: str = Field(
        default="",
        description="comma-separated addresses or networks of reverse proxies whose "
        "X-Forwarded-For entry names the client",
    )
    login_free_failures: int = Field(
        default=5, ge=1, description="failures per account and address before back-off"
    )
    login_free_failures_per_address: int = Field(
        default=20, ge=1, description="failures per address (any account) before back-off"
    )
    login_backoff_base_s: float = Field(default=1.0, gt=0, description="first back-off, s")
    login_backoff_max_s: float = Field(default=900.0, gt=0, description="longest back-off, s")
    login_forget_s: float = Field(
        default=3600.0, gt=0, description="failures older than this (none since) are forgotten"
    )
    # -- audit chain (README, "Audit trail")
    audit_key: str = Field(default=DEFAULT_AUDIT_KEY, description="HMAC key of the audit chain")
    audit_anchor_period_s: float = Field(
        default=60.0, gt=0, description="the API anchors the chain head this often, s"
    )
    audit_anchor_file: Path | None = Field(
        default=None, description="default {data_dir}/audit-anchors.log"
    )
    site_time_zone: str = Field(
        default="UTC", description="IANA time zone of a new site (session days, report dates)"
    )
    fhir_base: str = Field(
        default="https://rehab-station.invalid/fhir",
        description="base of the FHIR identifier systems and canonical URLs of this installation",
    )

    @field_validator("trusted_proxies")
    @classmethod
    def _proxies_are_addresses(cls, value: str) -> str:
        for part in value.split(","):
            if part.strip():
                try:
                    ipaddress.ip_network(part.strip(), strict=False)
                except ValueError:
                    raise ValueError(
                        f"REHAB_TRUSTED_PROXIES: {part.strip()!r} is not an address or network"
                    ) from None
        return value

    @model_validator(mode="after")
    def _refuse_weak_secret_in_production(self) -> Settings:
        if self.env == "production" and (
            self.secret_key == DEFAULT_SECRET or len(self.secret_key) < 32
        ):
            raise ValueError(
                "REHAB_SECRET_KEY must be set to a random value of at least 32 characters "
                "when REHAB_ENV=production"
            )
        if self.env == "production" and (
            self.audit_key == DEFAULT_AUDIT_KEY or len(self.audit_key) < 32
        ):
            raise ValueError(
                "REHAB_AUDIT_KEY must be set to a random value of at least 32 characters "
                "when REHAB_ENV=production"
            )
        return self

    @property
    def audit_anchor_path(self) -> Path:
        return self.audit_anchor_file or self.data_dir / "audit-anchors.log"

    @property
    def advertised_host(self) -> str:
        if self.advertise_host:
            return self.advertise_host
        if self.viser_bind_host in ("0.0.0.0", "::"):
            return socket.gethostname()
        return self.viser_bind_host

    @property
    def control_bind_port(self) -> int:
        return self.control_port if self.control_port is not None else self.port + 1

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
