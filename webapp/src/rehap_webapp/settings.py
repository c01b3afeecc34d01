"""The webapp's settings: defaults, then a TOML file, then the environment, then flags.

Environment variables are ``REHAP_WEB_<FIELD>`` (``REHAP_WEB_PORT=8081``,
``REHAP_WEB_DB_URL=sqlite:////srv/rehap/web.sqlite3``); list fields take JSON
(``REHAP_WEB_ZENOH_CONNECT='["tcp/127.0.0.1:7447"]'``). The file is
``REHAP_WEB_CONFIG`` (or ``rehap web --config FILE``), TOML with the same
field names at the top level. Flags given to ``rehap web`` win over both.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict, TomlConfigSettingsSource

from rehap_gateway.api.zenoh_config import DEFAULT_ENDPOINT

__all__ = ["WebSettings", "default_data_dir", "load_settings"]

CONFIG_ENV = "REHAP_WEB_CONFIG"


def default_data_dir() -> Path:
    state_home = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(state_home) / "rehap"


class WebSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="REHAP_WEB_", extra="forbid")

    host: str = "127.0.0.1"  # loopback unless a deployment says otherwise
    port: int = Field(default=8080, ge=0, le=65535)
    data_dir: Path = Field(default_factory=default_data_dir)
    db_url: str | None = None  # default: SQLite file webapp.sqlite3 in data_dir
    # Zenoh: the gateway router(s) to connect to, in client mode (the CLI's
    # --listen/--connect/--zenoh-* flags build the full ZenohSettings).
    zenoh_enabled: bool = True
    zenoh_connect: list[str] = Field(default_factory=lambda: [DEFAULT_ENDPOINT])
    # Browser sessions: the cookie is HttpOnly, SameSite=Strict, and Secure
    # (browsers treat http://127.0.0.1 and http://localhost as secure contexts).
    cookie_secure: bool = True
    session_hours: float = Field(default=12.0, gt=0)
    # A session cookie's sign-in, read from the database, is used for this long without reading it
    # again (0: every request reads it). A logout here holds at once; a change made elsewhere
    # (another instance's logout, a user disabled in the database) holds after at most this long.
    session_cache_s: float = Field(default=2.0, ge=0, le=10)
    # Extra origins allowed for cookie-authenticated WebSockets (the app's own is always allowed).
    allowed_origins: list[str] = Field(default_factory=list)
    # Login throttling: this many failures for one user name or one client
    # address within the window lock that name/address out for lockout_s.
    login_max_failures: int = Field(default=5, ge=1)
    login_window_s: float = Field(default=300.0, gt=0)
    login_lockout_s: float = Field(default=300.0, gt=0)
    # Live push: the fastest state rate a WebSocket client may ask for.
    ws_max_state_hz: float = Field(default=50.0, gt=0, le=100)
    # Commands to the gateway: how long to wait for its answer.
    command_timeout_s: float = Field(default=5.0, gt=0)
    # Request bodies larger than this are refused (413) before they are read or parsed, signed in or not.
    max_body_bytes: int = Field(default=2 * 1024 * 1024, ge=1024)
    # WebSockets: how often the session or token behind one is checked again (also on every client message).
    ws_recheck_s: float = Field(default=15.0, gt=0, le=30)

    @field_validator("data_dir")
    @classmethod
    def _expand(cls, value: Path) -> Path:
        return value.expanduser()

    @property
    def database_url(self) -> str:
        return self.db_url or f"sqlite:///{self.data_dir / 'webapp.sqlite3'}"

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        sources: list[PydanticBaseSettingsSource] = [init_settings, env_settings]
        config_file = os.environ.get(CONFIG_ENV)
        if config_file:
            sources.append(TomlConfigSettingsSource(settings_cls, toml_file=Path(config_file)))
        return tuple(sources)


def load_settings(config_file: str | None = None, **overrides: Any) -> WebSettings:
    """Settings from file + environment, with ``overrides`` (flags; None = not given) on top."""
    given = {k: v for k, v in overrides.items() if v is not None}
    if config_file is None:
        return WebSettings(**given)
    if not Path(config_file).is_file():
        raise ValueError(f"settings file {config_file} does not exist")
    previous = os.environ.get(CONFIG_ENV)
    os.environ[CONFIG_ENV] = config_file
    try:
        return WebSettings(**given)
    finally:
        if previous is None:
            os.environ.pop(CONFIG_ENV, None)
        else:
            os.environ[CONFIG_ENV] = previous
