"""Discovery as in ``pupil_labs.realtime_api.simple``, returning corrected devices."""

from __future__ import annotations

import asyncio
from typing import Any

from pupil_labs.realtime_api.discovery import DiscoveredDeviceInfo
from pupil_labs.realtime_api.discovery import Network as _AsyncNetwork

from .device import Device


def discover_devices(search_duration_seconds: float, **correction: Any) -> list[Device]:
    """As the original, returning corrected :class:`~.device.Device` objects.

    ``correction`` keywords go to :class:`~.device.Device` (``profile``, ``scene_camera``, ...).
    """

    async def _discover() -> tuple[DiscoveredDeviceInfo, ...]:
        async with _AsyncNetwork() as network:
            await asyncio.sleep(search_duration_seconds)
            return network.devices

    return [_from_discovered(dev, correction) for dev in asyncio.run(_discover())]


def discover_one_device(max_search_duration_seconds: float | None = 10.0, **correction: Any
                        ) -> Device | None:
    """As the original, returning a corrected :class:`~.device.Device` (or None if none found)."""

    async def _discover() -> DiscoveredDeviceInfo | None:
        async with _AsyncNetwork() as network:
            return await network.wait_for_new_device(max_search_duration_seconds)

    dev = asyncio.run(_discover())
    return None if dev is None else _from_discovered(dev, correction)


def _from_discovered(dev: DiscoveredDeviceInfo, correction: dict[str, Any]) -> Device:
    return Device(dev.addresses[0], dev.port, full_name=dev.name, dns_name=dev.server, **correction)
