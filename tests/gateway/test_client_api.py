"""The client library's session handling and asyncio form."""

from __future__ import annotations

import asyncio
import threading
import time

import zenoh

from rehap_gateway.api.client import GatewayClient, open_session
from rehap_gateway.api.models import Hold
from rehap_gateway.api.zenoh_config import ZenohSettings, build_config

from test_zenoh_helpers import DEVICE, Rig, endpoint, free_port, rig  # noqa: F401


def test_acommand_awaits_the_typed_reply_without_blocking_the_loop(rig: Rig) -> None:
    client = GatewayClient(rig.client_session(), DEVICE)

    async def main():
        ticks = 0

        async def ticker():
            nonlocal ticks
            while True:
                ticks += 1
                await asyncio.sleep(0.001)

        task = asyncio.create_task(ticker())
        reply = await client.acommand(Hold(request_id="a1"), timeout_s=3)
        task.cancel()
        return reply, ticks

    reply, ticks = asyncio.run(main())
    assert reply.request_id == "a1" and reply.refusal == "wrong_state"
    assert ticks >= 1


def test_a_client_started_before_the_gateway_connects_once_the_router_is_up() -> None:
    port = free_port()
    opened: list[zenoh.Session] = []
    thread = threading.Thread(target=lambda: opened.append(open_session(ZenohSettings.for_client([endpoint(port)]), 10)))
    thread.start()
    time.sleep(0.5)  # the client is already trying
    router = zenoh.open(build_config(ZenohSettings.for_gateway(listen=[endpoint(port)])))
    try:
        thread.join(10)
        assert opened, "the client never connected"
        opened[0].close()
    finally:
        router.close()


def test_a_client_with_no_router_gives_up_with_a_clear_error() -> None:
    started = time.monotonic()
    try:
        open_session(ZenohSettings.for_client([endpoint(free_port())]), connect_timeout_s=0.5)
    except ConnectionError as error:
        assert "no Zenoh router reachable" in str(error)
    else:
        raise AssertionError("opened a session with no router")
    assert time.monotonic() - started < 3


def test_closing_the_client_undeclares_its_subscriptions(rig: Rig) -> None:
    session = rig.client_session()
    client = GatewayClient(session, DEVICE)
    client.on_state(lambda s: None)
    client.on_event(lambda e: None)
    client.close()  # not its session: that stays open
    assert not session.is_closed()
    publisher = rig.server._publishers["state"]
    deadline = time.monotonic() + 5
    while publisher.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not publisher.matching_status.matching
