"""The [robot.naoqi] table, the NAOqi 2.9 authentication profile and the factory wiring."""

from __future__ import annotations

import time
from typing import Any

import pytest

from hardware.errors import RobotNotConnected
from hardware.factory import make_config, make_robot
from hardware.naoqi.auth import UserTokenAuthenticatorFactory
from hardware.naoqi.config import NaoqiConfig
from hardware.naoqi.robot import NaoqiRobot
from hardware.naoqi_emulator.emulator import NaoqiEmulator
from pepper_app.core.clock import WallClock
from pepper_app.core.errors import ConfigError


def test_the_factory_builds_a_naoqi_robot_from_a_table() -> None:
    config = make_config(
        "naoqi", {"url": "tcps://10.0.0.5:9503", "user": "nao", "token": "t"}, "[robot.naoqi]"
    )
    assert isinstance(config, NaoqiConfig) and config.authenticated
    robot = make_robot("naoqi", config, WallClock())
    assert isinstance(robot, NaoqiRobot) and not robot.is_connected


@pytest.mark.parametrize(
    ("table", "field"),
    [
        ({"url": "http://10.0.0.5:9559"}, "url"),
        ({"url": "tcp://10.0.0.5"}, "url"),
        ({"user": "nao"}, "token"),
        ({"tts_speed": 20.0}, "tts_speed"),
        ({"heartbeat_timeout_s": 0.0}, "heartbeat_timeout_s"),
        ({"stt": "vosk"}, "stt"),
        ({"listen_vocabulary": []}, "listen_vocabulary"),
        ({"body_language": "wild"}, "body_language"),
        ({"colour": "red"}, "colour"),
    ],
)
def test_bad_values_name_the_field(table: dict[str, Any], field: str) -> None:
    with pytest.raises(ConfigError) as info:
        make_config("naoqi", table, "[robot.naoqi]")
    assert info.value.field == field and "[robot.naoqi]" in str(info.value)


def test_the_authenticator_hands_libqi_user_and_token() -> None:
    factory = UserTokenAuthenticatorFactory("nao", "secret")
    auth = factory.newAuthenticator()
    assert auth.initialAuthData() == {"user": "nao", "token": "secret"}
    assert factory.created == 1


def test_a_user_and_token_install_the_authenticator_on_every_session(
    emulator: NaoqiEmulator, make_config: Any
) -> None:
    # libqi here cannot serve tcps (no server certificate API), so the 2.9 profile is
    # checked through its wiring: libqi asks the factory for an authenticator per
    # connection, on plain tcp too.
    robot = NaoqiRobot(make_config(emulator.url, user="nao", token="secret"), WallClock())
    robot.connect()
    first = robot.connection.authenticator
    assert first is not None and first.created >= 1
    emulator.kill()
    emulator.restart()
    deadline = time.monotonic() + 10.0
    while robot.connection.reconnects < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert robot.connection.reconnects == 1
    assert robot.connection.authenticator is not None
    assert robot.connection.authenticator.created >= 1
    robot.disconnect()


def test_tcps_without_a_server_is_a_clear_error(make_config: Any) -> None:
    robot = NaoqiRobot(make_config("tcps://127.0.0.1:9", user="nao", token="t"), WallClock())
    with pytest.raises(RobotNotConnected, match=r"tcps://127\.0\.0\.1:9"):
        robot.connect(timeout_s=1.0)
