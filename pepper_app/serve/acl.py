"""zenoh access control for a fleet: read an ACL file, or build the default one.

`fleet_acl` is the policy the README and `examples/fleet/acl.json5`
describe: default deny; each robot's certificate (common name = robot id) may
publish, subscribe and hold liveliness tokens under its own `pepper/<robot_id>/**`
only, query `pepper/policy/**` and `pepper/affect/**` and see the servers'
tokens; the servers' certificates may declare the queryables under their
service and reply. zenoh checks rules per message kind and direction on the
node where access control is enabled (the router), both ways: what a subject may
send is an ingress rule, what it may receive an egress one.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pepper_app.core.errors import ConfigError
from pepper_app.core.tables import one_line, read_json5_text

ROBOT_INGRESS = ("put", "delete", "declare_subscriber", "liveliness_token")
CLIENT_MESSAGES = ("query", "declare_liveliness_subscriber", "liveliness_query")


def read_acl(path: Path) -> dict[str, Any]:
    """The `access_control` object of a JSON5 file.

    Raises:
        ConfigError: the file is unreadable, not UTF-8, nested too deep for zenoh's
            parser (see `read_json5_text`), or not a zenoh access_control object;
            the message is one line.
    """
    import zenoh

    text = read_json5_text(Path(path), "[serve]", "access_control")
    config = zenoh.Config()
    try:
        config.insert_json5("access_control", text)
    except zenoh.ZError as exc:
        raise ConfigError(
            "[serve]",
            "access_control",
            str(path),
            f"a zenoh access_control object ({one_line(exc)})",
        ) from exc
    import json

    result: dict[str, Any] = json.loads(config.get_json("access_control"))
    return result


def fleet_acl(robots: list[str], servers: dict[str, str]) -> dict[str, Any]:
    """Default-deny rules for `robots` (ids = cert CNs) and `servers` (CN -> service)."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for robot in robots:
        own = [f"pepper/{robot}/**"]
        rules += [
            _rule(f"{robot}-own-in", ROBOT_INGRESS, "ingress", own),
            _rule(
                f"{robot}-own-out",
                ("put", "delete", "declare_subscriber", "liveliness_token"),
                "egress",
                own,
            ),
            _rule(
                f"{robot}-query", ("query",), "ingress", ["pepper/policy/**", "pepper/affect/**"]
            ),
            _rule(f"{robot}-reply", ("reply",), "egress", ["pepper/policy/**", "pepper/affect/**"]),
            _rule(
                f"{robot}-presence-in",
                ("declare_liveliness_subscriber", "liveliness_query"),
                "ingress",
                ["pepper/servers/**"],
            ),
            _rule(f"{robot}-presence-out", ("liveliness_token",), "egress", ["pepper/servers/**"]),
        ]
        subjects.append({"id": f"{robot}-cert", "cert_common_names": [robot]})
        policies.append(
            {
                "id": f"{robot}-policy",
                "rules": [
                    f"{robot}-own-in",
                    f"{robot}-own-out",
                    f"{robot}-query",
                    f"{robot}-reply",
                    f"{robot}-presence-in",
                    f"{robot}-presence-out",
                ],
                "subjects": [f"{robot}-cert"],
            }
        )
    for name, service in servers.items():
        keys = [f"pepper/{service}/**"]
        rules += [
            _rule(f"{name}-serve-in", ("declare_queryable", "reply"), "ingress", keys),
            _rule(f"{name}-serve-out", ("query",), "egress", keys),
            _rule(
                f"{name}-token-in",
                ("liveliness_token",),
                "ingress",
                [f"pepper/servers/{service}/**"],
            ),
        ]
        subjects.append({"id": f"{name}-cert", "cert_common_names": [name]})
        policies.append(
            {
                "id": f"{name}-policy",
                "rules": [f"{name}-serve-in", f"{name}-serve-out", f"{name}-token-in"],
                "subjects": [f"{name}-cert"],
            }
        )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _rule(
    rule_id: str, messages: tuple[str, ...], flow: str, key_exprs: list[str]
) -> dict[str, Any]:
    return {
        "id": rule_id,
        "messages": list(messages),
        "flows": [flow],
        "permission": "allow",
        "key_exprs": key_exprs,
    }


def write_fleet_acl(path: Path, robots: list[str], servers: list[str]) -> None:
    """Write `fleet_acl` of `robots` and `servers` to `path` as indented JSON.

    A server name ending in `-server` serves the service before it
    (`policy-server` serves `pepper/policy/**`); any other serves its own name.
    """
    services = {s: s.removesuffix("-server") for s in servers}
    path.write_text(json.dumps(fleet_acl(robots, services), indent=2) + "\n", encoding="utf-8")
