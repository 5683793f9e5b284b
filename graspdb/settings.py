"""The one configuration object, read from ``GRASPDB_*`` environment variables.

Every knob of the service lives here so the README can document them in one table.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict

REPO_ROOT = Path(__file__).resolve().parent.parent
# Seconds between an item's soft time limit (the handler is interrupted and records a timeout)
# and its hard one (the pool process is killed): time to unwind out of a C call.
HARD_LIMIT_GRACE = 10.0


class Settings(BaseSettings):
    """Service and store configuration (environment prefix ``GRASPDB_``)."""

    model_config = SettingsConfigDict(env_prefix="GRASPDB_", extra="ignore")

    store: Path | None = Field(
        default=None,
        description="Store directory; default models_store/data/<profile>.",
    )
    profile: str = Field(default="small", description="Store profile built when no store exists.")

    # --- service: broker, network, auth -------------------------------------------------
    redis_url: str | None = Field(
        default=None,
        description="Redis URL (broker + job records); unset: `graspdb serve` starts an embedded one.",
    )
    redis_dir: Path = Field(
        default=REPO_ROOT / "models_store" / "data" / "redis",
        description="Data directory (AOF) of the embedded Redis.",
    )
    redis_appendfsync: Literal["always", "everysec"] = Field(
        default="everysec",
        description="fsync policy of the embedded Redis's AOF: `everysec` (a crash of the Redis process loses "
                    "nothing; a crash of the machine may lose the last second) or `always` (an accepted job "
                    "survives a machine crash too, for one fsync per write: 2-3 ms a request, more on a busy disk).",
    )
    host: str = Field(default="127.0.0.1", description="Address the API binds to.")
    port: int = Field(default=8000, ge=0, le=65535, description="Port the API binds to.")
    api_key: SecretStr | None = Field(
        default=None, description="If set, every /v1 request needs header X-API-Key with it."
    )
    # --- limits ---------------------------------------------------------------------------
    max_body_bytes: int = Field(
        default=64 * 1024 * 1024, gt=0, description="Largest request body (413 above)."
    )
    max_points: int = Field(
        default=1_000_000, gt=0, description="Most points in one cloud (422 above)."
    )
    max_batch_items: int = Field(default=1000, gt=0, description="Most items in one POST /v1/jobs.")
    max_queued_items: int = Field(
        default=5000, gt=0,
        description="Most items accepted and not yet finished; a request or batch that would pass it "
                    "is refused whole with 503 and Retry-After.",
    )
    # --- jobs and queue -------------------------------------------------------------------
    wait_default: float = Field(
        default=5.0, ge=0, description="Seconds an algorithm endpoint waits for its result."
    )
    wait_max: float = Field(default=60.0, ge=0, description="Largest accepted ?wait=.")
    job_expiry: int = Field(
        default=7 * 24 * 3600, gt=0,
        description="Seconds a job record, its payloads and results live in Redis.",
    )
    upload_expiry: int = Field(
        default=24 * 3600, gt=0, description="Seconds an uploaded cloud (POST /v1/clouds) lives."
    )
    workers: int = Field(default=1, ge=0, description="Worker processes `graspdb serve` starts.")
    worker_concurrency: int = Field(
        default=1, gt=0, description="Pool processes per worker (Celery --concurrency)."
    )
    task_max_retries: int = Field(
        default=5, ge=0, description="Retries of a task after a transient (Redis) error."
    )
    visibility_timeout: int = Field(
        default=300, gt=0,
        description="Seconds before an unacknowledged task (its worker died) is re-delivered; "
                    "keep it above the longest item.",
    )
    item_time_limit: float = Field(
        default=120.0, gt=0,
        description="Seconds one item may run (Celery soft time limit) before it ends as a timeout "
                    "error; a pool process still busy 10 s later is killed and replaced (hard limit).",
    )
    item_time_limits: dict[str, float] = Field(
        default_factory=dict,
        description='Per-kind time limits overriding item_time_limit, JSON: {"retrieve": 300}.',
    )
    requeue_after: float = Field(
        default=120.0, gt=0,
        description="Seconds without progress after which a worker re-enqueues a job's missing items "
                    "(while the queue is empty: the safety net for a lost message).",
    )

    def time_limits(self, kind: str) -> tuple[float, float]:
        """``(soft, hard)`` seconds for an item of ``kind`` (hard = soft + HARD_LIMIT_GRACE)."""
        soft = self.item_time_limits.get(kind, self.item_time_limit)
        return soft, soft + HARD_LIMIT_GRACE

    def store_path(self, profile: str | None = None) -> Path:
        """Where the store lives: ``GRASPDB_STORE`` or ``models_store/data/<profile>``."""
        if self.store is not None:
            return Path(self.store)
        return REPO_ROOT / "models_store" / "data" / (profile or self.profile)


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process-wide settings (cached; tests call ``get_settings.cache_clear()``)."""
    return Settings()
