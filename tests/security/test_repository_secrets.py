"""No secret is in the repository: every tracked file (``git ls-files``) is
scanned for private keys, key and keystore files, well-known token formats,
password hashes and passwords written into deployment configuration. deploy/
ships the scripts that make credentials (make-secrets.sh, make-certs.sh),
whose output directory git ignores. Test fixtures' passwords (tests/) are
throwaway and only ever used against throwaway databases; they are not
scanned for ``password = "..."``."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SECRET_PATTERNS = {
    "a private key": re.compile(r"-----BEGIN (?:[A-Z0-9]+ )*PRIVATE KEY-----"),
    "an AWS access key": re.compile(r"\b(?:AKIA|ASIA)[0-9A-Z]{16}\b"),
    "a GitHub token": re.compile(r"\bgh[pousr]_[A-Za-z0-9]{36,}\b|\bgithub_pat_[A-Za-z0-9_]{40,}"),
    "a Slack token": re.compile(r"\bxox[abposr]-[A-Za-z0-9-]{10,}"),
    "an API secret key": re.compile(r"\bsk-(?:live|proj|ant)?[-_]?[A-Za-z0-9]{24,}"),
    "a password hash": re.compile(r"\$argon2(?:id|i|d)\$v=\d+\$m=\d+|\$2[aby]\$\d\d\$[./A-Za-z0-9]{53}"),
    "a JSON web token": re.compile(r"\beyJ[A-Za-z0-9_-]{10,}\.eyJ[A-Za-z0-9_-]{10,}\.[A-Za-z0-9_-]{10,}"),
}
SECRET_FILES = re.compile(r"(?:^|/)(?:id_rsa|id_ed25519|id_ecdsa|\.env|\.htpasswd|.*\.(?:pem|key|p12|pfx|jks|keystore|"
                          r"password|sqlite3?|db))$")
# "password: 'x'" style lines in configuration: a value that is not a placeholder or a reference
CONFIG_FILES = re.compile(r"(?:^deploy/|^docker-compose\.ya?ml$|\.(?:json5?|toml|ya?ml|ini|service|rules|env)$)")
CONFIG_PASSWORD = re.compile(r"""(?i)\b(?:password|passwd|secret|token)\b["']?\s*[:=]\s*["']([^"'\s$<{]{6,})["']""")


def _tracked() -> list[str]:
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    return [name for name in listed.decode().split("\0") if name]


def _text(name: str) -> str | None:
    path = ROOT / name
    if not path.is_file():  # deleted in the work tree, or a submodule
        return None
    data = path.read_bytes()
    return None if b"\0" in data[:8192] else data.decode("utf-8", errors="replace")


def test_no_tracked_file_holds_a_secret() -> None:
    files = _tracked()
    assert len(files) > 100, "git ls-files found almost nothing: the scan would prove nothing"
    found = []
    for name in files:
        if name == "tests/security/test_repository_secrets.py":
            continue  # its patterns describe what they look for
        if SECRET_FILES.search(name):
            found.append(f"{name}: a key, keystore, password or database file")
        text = _text(name)
        if text is None:
            continue
        for what, pattern in SECRET_PATTERNS.items():
            for match in pattern.finditer(text):
                found.append(f"{name}:{text.count(chr(10), 0, match.start()) + 1}: {what}")
        if CONFIG_FILES.search(name):
            for match in CONFIG_PASSWORD.finditer(text):
                found.append(f"{name}:{text.count(chr(10), 0, match.start()) + 1}: a password in configuration")
    assert not found, "\n".join(found)


def test_the_patterns_catch_what_they_are_for() -> None:
    """The scan's own check: each pattern matches a made-up sample (split so this file holds none whole)."""
    samples = {
        "a private key": "-----BEGIN " + "OPENSSH PRIVATE KEY-----",
        "an AWS access key": "AKIA" + "ABCDEFGHIJKLMNOP",
        "a GitHub token": "ghp_" + "a" * 36,
        "a Slack token": "xoxb-" + "1234567890-abc",
        "an API secret key": "sk-" + "A1b2" * 8,
        "a password hash": "$argon2id" + "$v=19$m=65536,t=3,p=4$c2FsdA$aGFzaA",
        "a JSON web token": "eyJ" + "hbGciOiJIUzI1NiJ9" + ".eyJ" + "zdWIiOiIxMjM0NSJ9" + "." + "c2lnbmF0dXJlX2hlcmU",
    }
    for what, sample in samples.items():
        assert SECRET_PATTERNS[what].search(sample), what
    assert CONFIG_PASSWORD.search('password: "hunter2-clinic"') and not CONFIG_PASSWORD.search('password: "${ZENOH_PW}"')
    assert SECRET_FILES.search("deploy/secrets/tls/ca.key") and not SECRET_FILES.search("deploy/make-certs.sh")


def test_the_credential_scripts_write_where_git_ignores() -> None:
    made = ["deploy/secrets/zenoh-users.txt", "deploy/secrets/webapp.password", "deploy/secrets/tls/ca.key",
            "deploy/secrets/tls/router.pem"]
    ignored = subprocess.run(["git", "check-ignore", *made], cwd=ROOT, capture_output=True, text=True).stdout.split()
    assert sorted(ignored) == sorted(made)
    for script in ("deploy/make-secrets.sh", "deploy/make-certs.sh"):
        assert script in _tracked() and "secrets" in (ROOT / script).read_text()
