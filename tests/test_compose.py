"""docker-compose.yml cannot run here (no Docker engine), so run each service's command locally
on loopback, with the file's own environment, hostnames mapped to 127.0.0.1."""

import json
import re
import subprocess
import sys
from pathlib import Path

import yaml

from tests.support.live import clean_env, ready, stop, stream_floor, wait_for_state

ROOT = Path(__file__).resolve().parents[1]


def interpolate(value: str, variables: dict[str, str]) -> str:
    """Compose's ${VAR:-default} substitution."""
    def sub(m: re.Match) -> str:
        return variables.get(m.group(1), m.group(3) or "")
    return re.sub(r"\$\{(\w+)(:-([^}]*))?\}", sub, value)


def service_env(name: str, svc: dict, services: dict, variables: dict[str, str], out: Path) -> dict[str, str]:
    """A service's environment as Compose gives it, hostnames and volumes mapped to this machine
    (each volume's host folder becomes a folder of the same name under `out`)."""
    env = {k: interpolate(str(v), variables) for k, v in svc.get("environment", {}).items()}
    for key, value in env.items():
        for host in services:
            value = value.replace(f"//{host}:", "//127.0.0.1:")
        value = value.replace("tcp://*:", "tcp://127.0.0.1:")
        for volume in svc.get("volumes", []):
            outside, inside = volume.split(":")
            folder = out / Path(outside).name
            folder.mkdir(exist_ok=True)
            value = value.replace(inside, str(folder))
        env[key] = value
    return env


def test_compose_services_run_as_a_two_site_session(tmp_path):
    """Started in the file's depends_on order, each receiver only once the sender it follows is
    publishing (Compose would start them in that order; here readiness is waited for, not
    assumed). The hub and the senders run until stopped, the receivers for 6 s of their own."""
    spec = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = spec["services"]
    # every port 0: the OS chooses, each server says where in its ready file, and a receiver is
    # given the port its sender got (the variable that sender's GAZELINK_BIND is built from)
    ports = {"GAZELINK_A_PORT": "0", "GAZELINK_B_PORT": "0"}
    ports |= {f"GAZELINK_HUB_{name}": "0" for name in ("XSUB", "XPUB", "CLOCK")}
    hub_ports = [interpolate(p, {k: "1234" for k in ports}) for p in services["hub"]["ports"]]
    assert hub_ports == ["1234:1234"] * 3
    commands = {n: svc["command"][1] for n, svc in services.items()}
    senders = [n for n, c in commands.items() if c == "send"]
    receivers = [n for n, c in commands.items() if c == "receive"]
    servers = [n for n in services if n not in receivers]  # the hub and the senders: until stopped
    assert set(senders) | set(receivers) | {"hub"} == set(services)
    assert all(set(services[r]["depends_on"]) <= set(senders) for r in receivers)
    procs, bound = {}, {}
    try:
        for name in ["hub"] + senders + receivers:
            svc = services[name]
            duration = "6" if name in receivers else "0"  # 0: until stopped
            for dep in svc.get("depends_on", []):
                try:
                    wait_for_state(bound[dep]["publish"], services[dep]["environment"]["GAZELINK_SITE"], [procs[dep]])
                except AssertionError as exc:  # with what each service has said so far
                    said = {n: (tmp_path / f"{n}.log").read_text(errors="replace")[-1500:] for n in procs}
                    raise AssertionError(f"{exc}\n{json.dumps(bound)}\n{said}") from None
                (variable,) = re.findall(r"\$\{(\w+)", services[dep]["environment"]["GAZELINK_BIND"])
                ports[variable] = bound[dep]["publish"].rpartition(":")[2]
            env = service_env(name, svc, services, ports | {"GAZELINK_DURATION": duration}, tmp_path)
            if name in servers:
                env["GAZELINK_READY_FILE"] = str(tmp_path / f"ready-{name}.json")
            cmd = svc["command"]
            assert cmd[0] == "gazelink"
            # each service's output to a file, not a pipe: a pipe nobody reads until the end could
            # fill and stop a long-running service in the middle of its write
            with open(tmp_path / f"{name}.log", "wb") as log:
                procs[name] = subprocess.Popen([sys.executable, "-m", "gazelink", *cmd[1:]], cwd=tmp_path,
                                               env=clean_env(**env), stdout=log, stderr=subprocess.STDOUT)
            if name in servers:
                bound[name] = ready(tmp_path / f"ready-{name}.json", procs[name])
        for name in receivers:
            procs[name].wait(timeout=300)
    finally:
        for name in servers:
            if name in procs:
                stop(procs[name])
    outputs = {name: (tmp_path / f"{name}.log").read_text(errors="replace") for name in procs}
    for name, p in procs.items():
        assert p.returncode == 0, f"{name} failed:\n{outputs[name]}"
    for site in ("a", "b"):
        stats = json.loads((tmp_path / "gazelink-out" / f"receive-{site}.json").read_text())
        # 30 Hz for 6 s is 180 sent: most when the receiver kept pace, fewer and newer when a
        # loaded machine slowed it (stream_floor); and nothing malformed
        assert stats["received"]["gaze"] >= stream_floor(stats, 120) and stats["dropped_total"] == 0, stats
        assert (tmp_path / "gazelink-out" / f"site-{site}.webm").stat().st_size > 10_000
