"""Shared test fixtures: free loopback ports and example alert, estimate and status payloads (:mod:`uavfdd.payloads`).

Keep fixtures here generic; component-specific helpers belong in the test file that uses them.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from typing import Any

import pytest


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    return _free_port(socket.SOCK_STREAM)


@pytest.fixture
def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    return _free_port(socket.SOCK_DGRAM)


@pytest.fixture
def zenoh_endpoint(free_tcp_port: int) -> str:
    """A Zenoh TCP endpoint on loopback with a fresh port, e.g. ``tcp/127.0.0.1:40123``."""
    return f"tcp/127.0.0.1:{free_tcp_port}"


def wait_for(cond: Callable[[], Any], timeout: float = 15.0) -> bool:
    """Poll ``cond`` until true (a generous deadline, not a timing assertion)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return False


def make_estimate(t_boot: float = 12.5, vehicle: str = "sys1", **over: Any) -> dict[str, Any]:
    p = {
        "vehicle": vehicle,
        "t_boot": t_boot,
        "active": True,
        "p_nf": 0.9,
        "p_af": 0.1,
        "fault": False,
        "x": {"V": 55.0, "alpha": 0.05, "beta": -0.01, "phi": 0.1, "theta": 0.04, "psi": 1.5},
        "f": {"V": 0.01, "alpha": 0.0, "beta": 0.0},
        "f_sigma": {"V": 0.3, "alpha": 0.002, "beta": 0.002},
        "f_weighted": {"V": 0.001, "alpha": 0.0, "beta": 0.0},
        "qd0": [0.0, 0.0, 0.0],
        "method": "dmae-ca",
    }
    p.update(over)
    return p


def make_alert(
    t_boot: float = 12.34, vehicle: str = "sys1", sensor: str = "airspeed", state: str = "raised", **over: Any
) -> dict[str, Any]:
    p = {
        "vehicle": vehicle,
        "t_boot": t_boot,
        "sensor": sensor,
        "state": state,
        "bias": 4.8,
        "bias_sigma": 0.3,
        "p_fault": 0.99,
        "method": "dmae-ca",
        "message": f"{sensor} fault {state}",
    }
    p.update(over)
    return p


def make_status(t_boot: float = 10.0, vehicle: str = "sys1", **over: Any) -> dict[str, Any]:
    p = {
        "vehicle": vehicle,
        "t_boot": t_boot,
        "state": "monitoring",
        "message": "",
        "method": "dmae-ca",
        "counters": {"queue_depth": 2, "rate_hz": 10.0, "dropped": 0},
        "active_alerts": [],
    }
    p.update(over)
    return p


@pytest.fixture
def payload_factory() -> dict[str, Callable[..., dict[str, Any]]]:
    """``{"estimate": make_estimate, "alert": make_alert, "status": make_status}``."""
    return {"estimate": make_estimate, "alert": make_alert, "status": make_status}
