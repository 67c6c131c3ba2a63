"""docker-compose.yml cannot run here (no Docker engine), so run each service's command locally
on loopback, with the file's own environment, hostnames mapped to 127.0.0.1."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import yaml

from gazelink.commands.demo import free_port_pair as free_pair

ROOT = Path(__file__).resolve().parents[1]


def interpolate(value: str, variables: dict[str, str]) -> str:
    """Compose's ${VAR:-default} substitution."""
    def sub(m: re.Match) -> str:
        return variables.get(m.group(1), m.group(3) or "")
    return re.sub(r"\$\{(\w+)(:-([^}]*))?\}", sub, value)


def test_compose_services_run_as_a_two_site_session(tmp_path):
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = compose["services"]
    assert set(services) == {"hub", "site-a-send", "site-b-send", "site-a-receive", "site-b-receive"}
    assert (ROOT / services["site-a-send"]["build"] / "Dockerfile").exists()
    variables = {"GAZELINK_A_PORT": str(free_pair()), "GAZELINK_B_PORT": str(free_pair()), "GAZELINK_DURATION": "6"}
    variables |= {f"GAZELINK_HUB_{name}": str(free_pair()) for name in ("XSUB", "XPUB", "CLOCK")}
    hub_ports = [interpolate(p, variables) for p in services["hub"]["ports"]]
    assert hub_ports == [f"{p}:{p}" for p in (variables[f"GAZELINK_HUB_{n}"] for n in ("XSUB", "XPUB", "CLOCK"))]
    procs = {}
    for name, svc in services.items():
        env = {k: interpolate(str(v), variables) for k, v in svc.get("environment", {}).items()}
        for key, value in env.items():
            for host in services:
                value = value.replace(f"//{host}:", "//127.0.0.1:")
            value = value.replace("tcp://*:", "tcp://127.0.0.1:")
            for volume in svc.get("volumes", []):
                outside, inside = volume.split(":")
                (tmp_path / Path(outside).name).mkdir(exist_ok=True)
                value = value.replace(inside, str(tmp_path / Path(outside).name))
            env[key] = value
        cmd = svc["command"]
        assert cmd[0] == "gazelink"
        procs[name] = subprocess.Popen([sys.executable, "-m", "gazelink", *cmd[1:]], cwd=tmp_path,
                                       env=os.environ | env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    outputs = {name: p.communicate(timeout=120)[0].decode(errors="replace") for name, p in procs.items()}
    for name, p in procs.items():
        assert p.returncode == 0, f"{name} failed:\n{outputs[name]}"
    for site, other in (("a", "b"), ("b", "a")):
        stats = json.loads((tmp_path / "gazelink-out" / f"receive-{site}.json").read_text())
        assert stats["received"]["gaze"] > 60 and stats["dropped_total"] == 0
        assert (tmp_path / "gazelink-out" / f"site-{site}.mp4").stat().st_size > 10_000
        assert other in stats["clock_offset_ns"]
