"""GatewayService's command routing without a device: every command gets a
typed answer; without a link, nothing is pretended."""

from __future__ import annotations

import asyncio

from conftest import free_port, run_async

from rehap_gateway.api import models as api
from rehap_gateway.service import GatewayService
from rehap_routines import DEFAULT_LIMITS


def test_without_a_device_every_command_is_refused_with_a_reason():
    async def main():
        # a port nobody listens on: the service keeps retrying, and says so
        service = GatewayService(f"socket://127.0.0.1:{free_port()}", device_id="nobody")
        seen = []
        unsubscribe = service.subscribe(seen.append)
        await service.start()
        try:
            cases = [
                (api.StartJob(routine="a10\n", limits=DEFAULT_LIMITS), "not_connected"),
                (api.Hold(), "no_job"), (api.Resume(), "no_job"), (api.Cancel(), "no_job"),
                (api.Estop(), "not_connected"), (api.Discomfort(), "not_connected"),
                (api.ClearFault(fault_code=1), "not_connected"),
                (api.Jog(femur_deg=10.0), "not_connected"), (api.JogKeepalive(), "wrong_state"),
            ]
            for request, refusal in cases:
                reply = await service.command(request.model_copy(update={"request_id": "r1"}))
                assert reply.status == "refused" and reply.refusal == refusal, (request.command, reply)
                assert reply.reason and reply.request_id == "r1" and reply.device_id == "nobody"
            async with asyncio.timeout(3):
                while not service.connection.last_error:
                    await asyncio.sleep(0.01)
            snapshot = service.snapshot()
            assert snapshot["connection"]["state"] in ("connecting", "disconnected")
            assert "cannot open" in snapshot["connection"]["last_error"]
            assert snapshot["job"] is None and snapshot["device"] is None
        finally:
            await service.stop()
        unsubscribe()
        assert service._listeners == []

    run_async(main(), 10)


def test_an_unknown_command_is_an_invalid_request():
    async def main():
        service = GatewayService("socket://127.0.0.1:1")
        reply = await service.command(type("Odd", (), {"command": "fly", "request_id": None})())
        assert reply.refusal == "invalid_request" and "fly" in reply.reason

    run_async(main(), 5)
