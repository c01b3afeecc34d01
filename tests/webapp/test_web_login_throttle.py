"""Login throttling: guessing one account from one place is stopped after a
few tries; it does not lock out the other users behind the same address
(every browser is 127.0.0.1 under `rehap up`), and concurrent guesses do not
get more tries than sequential ones."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

from conftest import PASSWORDS, make_web


def _login(web, user: str, password: str) -> int:
    return web.anon.post("/api/auth/login", json={"username": user, "password": password}).status_code


def test_guessing_one_account_does_not_lock_out_the_others_behind_the_same_address(tmp_path) -> None:
    web = make_web(tmp_path, login_max_failures=3, login_lockout_s=60)
    try:
        assert [_login(web, "admin", "wrong-password") for _ in range(4)] == [401, 401, 401, 429]
        assert _login(web, "admin", PASSWORDS["admin"]) == 429  # that account, from here: locked
        assert _login(web, "therapist", PASSWORDS["therapist"]) == 200  # the others: not
    finally:
        web.close()


def test_spraying_many_accounts_from_one_address_is_stopped_too(tmp_path) -> None:
    web = make_web(tmp_path, login_max_failures=2, login_lockout_s=60)
    try:
        # 2 per user, 10 x 2 = 20 per address: the 21st failure's address is locked
        codes = [_login(web, f"nobody-{i}", "wrong-password") for i in range(10) for _ in range(2)]
        assert codes == [401] * 20
        assert _login(web, "nobody-new", "wrong-password") == 429
        assert _login(web, "therapist", PASSWORDS["therapist"]) == 429
    finally:
        web.close()


def test_concurrent_guesses_get_no_more_tries_than_the_limit(tmp_path) -> None:
    web = make_web(tmp_path, login_max_failures=5, login_lockout_s=60)
    try:
        with ThreadPoolExecutor(max_workers=20) as pool:
            codes = list(pool.map(lambda _: _login(web, "admin", "wrong-password"), range(40)))
        assert codes.count(401) <= 5, codes
        assert set(codes) <= {401, 429}
    finally:
        web.close()
