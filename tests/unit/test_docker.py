"""docker/: everything around the image that can be checked without a Docker engine.

No engine runs on the development machines or in CI, so the image itself is never built here. What is
checked instead: the Dockerfile installs what scripts/setup.sh installs (same Debian list, same filter, same
pip install), its security and health basics, the compose file's shape, hadolint and shellcheck, and the two
scripts the container runs (entrypoint.sh with a fake `voxcast`, healthcheck.py against a real HTTP server).
Settings are read from server/config.py so that a new setting that is not wired through fails here.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import threading
import tomllib
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
import yaml

from server.config import Settings

ROOT = Path(__file__).resolve().parents[2]
DOCKER = ROOT / "docker"
DOCKERFILE = (DOCKER / "Dockerfile").read_text()
SETUP_SH = (ROOT / "scripts" / "setup.sh").read_text()
COMPOSE = yaml.safe_load((DOCKER / "compose.yaml").read_text())
FIELDS = list(Settings.model_fields)
ENV_NAMES = [f"VOXCAST_{name.upper()}" for name in FIELDS]


def instructions(keyword: str) -> list[str]:
    """Arguments of every Dockerfile instruction `keyword`, with line continuations joined."""
    joined = re.sub(r"\\\n", " ", DOCKERFILE)
    return [m.group(1).strip() for m in re.finditer(rf"^{keyword}\s+(.*)$", joined, re.MULTILINE)]


def image_env() -> dict[str, str]:
    env: dict[str, str] = {}
    for args in instructions("ENV"):
        env.update(dict(pair.split("=", 1) for pair in shlex.split(args)))
    return env


def run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    """Run a command, capturing text output; the test reads the exit status itself."""
    return subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=60, **kw)


def tool(name: str) -> str:
    """A linter from the test extra (installed next to this Python), never silently absent."""
    found = shutil.which(name, path=str(Path(sys.executable).parent)) or shutil.which(name)
    assert found, f"{name} is missing: install the test extra (scripts/setup.sh test)"
    return found


# ---- the Dockerfile and scripts/setup.sh share one install -------------------------------------------------
def runtime_list() -> str:
    lists = re.search(r"^lists=\((\S+)\)", SETUP_SH, re.MULTILINE)
    assert lists, "scripts/setup.sh no longer names its runtime package list as lists=(...)"
    return lists.group(1)


def test_dockerfile_installs_the_setup_scripts_package_list():
    copied = [a.split() for a in instructions("COPY") if runtime_list() in a.split()]
    assert copied, f"the Dockerfile does not COPY {runtime_list()}"
    dest = copied[0][-1]
    install = [r for r in instructions("RUN") if "apt-get install" in r]
    assert len(install) == 1 and dest in install[0] and "xargs" in install[0], install
    assert re.search(rf"{re.escape(dest)}\s*\|[^&]*\|\s*xargs[^&]*apt-get install", install[0]), install[0]
    packages = (ROOT / runtime_list()).read_text()
    for pkg in ("libegl1", "libegl-mesa0", "libgl1-mesa-dri"):  # glvnd EGL + Mesa EGL/llvmpipe
        assert re.search(rf"^{re.escape(pkg)}\s*$", packages, re.MULTILINE), pkg


def test_the_dockerfile_reads_the_list_exactly_as_setup_sh_does(tmp_path):
    """Both filters, cut out of the two files and run by bash, give the same packages."""
    setup_cmd = re.search(r"for pkg in \$\((grep [^)]*)\)", SETUP_SH).group(1)
    dest = next(a.split()[-1] for a in instructions("COPY") if runtime_list() in a.split())
    install = next(r for r in instructions("RUN") if "apt-get install" in r)
    docker_cmd = re.search(rf"(grep [^|]*{re.escape(dest)}(?:\s*\|\s*awk '[^']*')?)", install).group(1)
    tricky = tmp_path / "list.txt"
    tricky.write_text("# comment\n  # indented comment\n\nlibfoo1\n  \nlibbar2  \n\tlibbaz3\n")
    for source in (ROOT / runtime_list(), tricky):
        q = shlex.quote(str(source))
        ours = run(["bash", "-c", docker_cmd.replace(dest, q)])
        theirs = run(["bash", "-c", setup_cmd.replace('"${lists[@]}"', q)])
        assert ours.stdout.split() == theirs.stdout.split() and ours.stdout.split(), (ours, theirs)


def test_the_project_is_pip_installed_as_setup_sh_installs_it():
    assert re.search(r'pip install -q -e "\.\$extras"', SETUP_SH), "setup.sh changed how it installs"
    runs = instructions("RUN")
    assert any(re.search(r"pip install\b[^&]*\s-e \.(\s|$)", r) for r in runs), "no editable install of ."
    assert any(a.split()[-1] == "." and a.split()[-2] == "." for a in instructions("COPY")), "no COPY . ."
    # The dependency layer installs the lock, hashes checked; the project itself adds nothing unpinned.
    assert any("--require-hashes" in r and "-r requirements.lock" in r for r in runs), runs
    assert any(re.search(r"pip install\b[^&]*--no-deps -e \.(\s|$)", r)
               for r in runs), "the -e . may pull deps"


def test_the_lock_pins_every_dependency_within_pyproject_ranges():
    """docker/requirements.lock (scripts/lock.sh) must agree with pyproject.toml: a dependency added, dropped
    or narrowed there without a new lock fails here."""
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    lock_text = (DOCKER / "requirements.lock").read_text()
    pins = {canonicalize_name(m.group(1)): m.group(2)
            for m in re.finditer(r"^([A-Za-z0-9_.-]+)==(\S+) \\$", lock_text, re.MULTILINE)}
    assert pins and all(f"{name}==" in lock_text for name in ("numpy", "moderngl"))
    entries = re.findall(r"^[A-Za-z0-9_.-]+==\S+ \\\n((?:    --hash=sha256:[0-9a-f]{64}(?: \\)?\n)+)",
                         lock_text,
                         re.MULTILINE)
    assert len(entries) == len(pins), "every pin carries its hashes"
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    deps = [Requirement(d) for d in project["dependencies"]]
    for req in deps:
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} is in pyproject.toml but not in the lock: run scripts/lock.sh"
        assert req.specifier.contains(pins[name], prereleases=True), (req, pins[name])
    assert "uvloop" in pins and "httptools" in pins  # uvicorn[standard]'s extras are locked too


def test_base_image_is_pinned_and_the_user_is_not_root():
    base = re.search(r"^ARG PYTHON_IMAGE=(\S+)$", DOCKERFILE, re.MULTILINE).group(1)
    assert re.fullmatch(r"python:3\.11\.\d+-slim-bookworm", base), base
    assert instructions("FROM") == ["${PYTHON_IMAGE} AS build", "${PYTHON_IMAGE} AS runtime"]
    user = instructions("USER")
    assert user and user[-1].split(":")[0] not in ("root", "0"), user
    assert f"--uid {user[-1].split(':')[0]}" in DOCKERFILE


def test_port_health_and_entrypoint_are_wired():
    env = image_env()
    assert instructions("EXPOSE") == [env["VOXCAST_PORT"]] == [str(Settings.model_fields["port"].default)]
    assert env["VOXCAST_HOST"] == "0.0.0.0" and env["PATH"].startswith("/opt/venv/bin:")
    health = instructions("HEALTHCHECK")[0]
    cmd = json.loads(health.split(" CMD ", 1)[1])
    assert cmd == COMPOSE["x-voxcast"]["healthcheck"]["test"][1:]
    copied = next(a for a in instructions("COPY") if "docker/healthcheck.py" in a)
    assert cmd[-1] == copied.split()[-1] + "healthcheck.py" and "docker/entrypoint.sh" in copied
    assert json.loads(instructions("ENTRYPOINT")[0]) == [copied.split()[-1] + "entrypoint.sh"]


def test_glvnd_lets_the_nvidia_runtime_provide_egl():
    assert "graphics" in image_env()["NVIDIA_DRIVER_CAPABILITIES"].split(",")
    vendor = "/usr/share/glvnd/egl_vendor.d/10_nvidia.json"
    src = next(a.split()[0] for a in instructions("COPY") if a.split()[-1] == vendor)
    icd = json.loads((ROOT / src).read_text())
    assert icd["ICD"]["library_path"] == "libEGL_nvidia.so.0" and icd["file_format_version"] == "1.0.0"
    assert Path(vendor).name < "50_mesa.json"  # glvnd tries vendors in file-name order


def test_dockerignore_keeps_local_state_and_secrets_out_but_not_what_copy_needs():
    patterns = [p for p in (ROOT / ".dockerignore").read_text().splitlines() if p and not p.startswith("#")]
    for needed in (".git", ".venv", "data", ".env", "**/.env"):
        assert needed in patterns, needed
    for args in instructions("COPY"):
        parts = args.split()
        if any(p.startswith("--from") for p in parts):
            continue  # from the build stage, not from the context
        for src in (p for p in parts[:-1] if not p.startswith("--") and p != "."):
            assert src.split("/")[0] not in patterns and (ROOT / src).exists(), src


def test_hadolint_passes_and_can_fail(tmp_path):
    hadolint = tool("hadolint")
    ok = run([hadolint, str(DOCKER / "Dockerfile")])
    assert ok.returncode == 0, ok.stdout + ok.stderr
    bad = tmp_path / "Dockerfile"
    bad.write_text("FROM python:latest\nRUN apt-get install curl\n")
    assert run([hadolint, str(bad)]).returncode != 0


def test_shellcheck_passes_on_the_entrypoint():
    out = run([tool("shellcheck"), "-s", "sh", str(DOCKER / "entrypoint.sh")])
    assert out.returncode == 0, out.stdout


# ---- compose ---------------------------------------------------------------------------------------------
def test_compose_has_both_profiles_the_named_volume_and_the_healthcheck():
    services = COMPOSE["services"]
    assert {tuple(s.get("profiles", ())) for s in services.values()} == {("cpu",), ("gpu",)}
    for svc in services.values():
        assert "voxcast-data:/data" in svc["volumes"] and svc["environment"]["VOXCAST_DATA_DIR"] == "/data"
        assert "healthcheck.py" in svc["healthcheck"]["test"][-1]
        assert (
            DOCKER / svc["build"]["context"] / svc["build"]["dockerfile"]
        ).resolve() == DOCKER / "Dockerfile"
    assert "voxcast-data" in COMPOSE["volumes"]
    gpu = next(s for s in services.values() if s["profiles"] == ["gpu"])
    (device,) = gpu["deploy"]["resources"]["reservations"]["devices"]
    assert device["driver"] == "nvidia" and {"gpu", "graphics"} <= set(device["capabilities"])
    cpu = next(s for s in services.values() if s["profiles"] == ["cpu"])
    assert "deploy" not in cpu


def test_compose_passes_every_setting():
    env = COMPOSE["x-voxcast"]["environment"]
    assert set(ENV_NAMES) <= set(env), set(ENV_NAMES) - set(env)
    assert env["VOXCAST_HOST"] == "0.0.0.0"


def shown(default) -> str:
    """A default as the README writes it, in backticks."""
    if isinstance(default, bool):
        return str(default).lower()
    if isinstance(default, (int, float)):
        return str(int(default))
    if default is None:
        return "unset"
    return json.dumps(default) if isinstance(default, list) else str(default)


def test_readme_documents_every_setting_with_its_default():
    """The image's value where the Dockerfile sets one (host, port, data dir), else server/config.py's."""
    readme = (DOCKER / "README.md").read_text()
    image = image_env()
    for name, env_name in zip(FIELDS, ENV_NAMES):
        row = re.search(rf"^\| `{env_name}` \|([^\n]*)$", readme, re.MULTILINE)
        assert row, f"docker/README.md has no table row for {env_name}"
        default = image.get(env_name, Settings.model_fields[name].get_default(call_default_factory=True))
        assert f"`{shown(default)}`" in row.group(1), (
            f"{env_name}: `{shown(default)}` not in {row.group(0)!r}"
        )


# ---- entrypoint.sh, with a fake voxcast on PATH ---------------------------------------------------------
@pytest.fixture
def entrypoint(tmp_path):
    """Run docker/entrypoint.sh in a clean environment; `voxcast` echoes its arguments."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "voxcast").write_text('#!/bin/sh\nprintf "ARGS:"; printf " %s" "$@"; echo\n')
    (bin_dir / "voxcast").chmod(0o755)
    (bin_dir / "python3").symlink_to(sys.executable)

    def start(*args: str, **env: str) -> subprocess.CompletedProcess:
        base = {"PATH": f"{bin_dir}:/usr/sbin:/usr/bin:/sbin:/bin", "VOXCAST_DATA_DIR": str(tmp_path / "d")}
        return run([str(DOCKER / "entrypoint.sh"), *args], env={**base, **env})

    return start


def served(result: subprocess.CompletedProcess) -> list[str]:
    lines = [line for line in result.stdout.splitlines() if line.startswith("ARGS:")]
    assert result.returncode == 0 and len(lines) == 1, result
    return lines[0].split()[1:]


def test_entrypoint_maps_the_environment_to_serve_flags(entrypoint, tmp_path):
    env = image_env()
    assert served(entrypoint(VOXCAST_DATA_DIR=str(tmp_path))) == [
        "serve",
        "--host",
        env["VOXCAST_HOST"],
        "--port",
        env["VOXCAST_PORT"],
        "--data",
        str(tmp_path),
        "--log-level",
        "info",
    ]
    data = tmp_path / "new" / "store"
    got = served(
        entrypoint(
            "--extra",
            VOXCAST_HOST="::",
            VOXCAST_PORT="9123",
            VOXCAST_DATA_DIR=str(data),
            VOXCAST_LOG_LEVEL="debug",
        )
    )
    assert got == [
        "serve",
        "--host",
        "::",
        "--port",
        "9123",
        "--data",
        str(data),
        "--log-level",
        "debug",
        "--extra",
    ]
    assert data.is_dir()  # created for the server


def test_entrypoint_execs_another_command(entrypoint):
    out = entrypoint("echo", "hello")
    assert out.returncode == 0 and out.stdout == "hello\n"


def test_entrypoint_treats_empty_as_unset_and_keeps_valid_settings(entrypoint):
    ok = entrypoint(
        VOXCAST_PORT="",
        VOXCAST_TOKEN="",
        VOXCAST_GL_DEVICE="",
        VOXCAST_MAX_SAMPLES_PER_FRAME="2.5e9",
        VOXCAST_DEMO_VOLUME="FALSE",
        VOXCAST_CORS_ORIGINS='["https://a.example"]',
        VOXCAST_RENDER_QUEUE_SIZE="4",
        VOXCAST_MARCH="compute",
        VOXCAST_GL_DEVICE_X="1",
    )
    assert served(ok)[3:5] == ["--port", "8000"]
    assert "auth: off" in ok.stderr and "VOXCAST_GL_DEVICE_X is not a voxcast setting" in ok.stderr
    gpu = "NVIDIA device" if os.path.exists("/dev/nvidiactl") else "no NVIDIA device visible"
    assert gpu in ok.stderr
    assert "auth: on" in entrypoint(VOXCAST_TOKEN="s3cret-long-enough-token").stderr


@pytest.mark.parametrize(
    "name, value",
    [
        ("VOXCAST_PORT", "http"),
        ("VOXCAST_PORT", "0"),
        ("VOXCAST_PORT", "65536"),
        ("VOXCAST_PORT", "-1"),
        ("VOXCAST_HOST", "a b"),
        ("VOXCAST_LOG_LEVEL", "loud"),
        ("VOXCAST_MAX_VOLUME_BYTES", "1GB"),
        ("VOXCAST_MAX_UPLOAD_BYTES", "-5"),
        ("VOXCAST_RENDER_QUEUE_SIZE", "0"),
        ("VOXCAST_MAX_IMAGE_PIXELS", "1e6"),
        ("VOXCAST_MAX_SAMPLES_PER_FRAME", "lots"),
        ("VOXCAST_MAX_SAMPLES_PER_FRAME", "0e5"),
        ("VOXCAST_DEMO_VOLUME", "maybe"),
        ("VOXCAST_GL_DEVICE", "gpu0"),
        ("VOXCAST_MARCH", "vulkan"),
        ("VOXCAST_CORS_ORIGINS", "https://a"),
        ("VOXCAST_CORS_ORIGINS", '{"a": 1}'),
    ],
)
def test_entrypoint_refuses_bad_values_with_a_clear_message(entrypoint, name, value):
    out = entrypoint(**{name: value})
    assert out.returncode == 64 and "ARGS:" not in out.stdout, out
    assert f"error: {name}='{value}'" in out.stderr, out.stderr


def test_entrypoint_refuses_a_data_dir_that_is_a_file(entrypoint, tmp_path):
    (tmp_path / "f").write_text("")
    out = entrypoint(VOXCAST_DATA_DIR=str(tmp_path / "f"))
    assert out.returncode == 64 and "VOXCAST_DATA_DIR=" in out.stderr and "not a directory" in out.stderr


def test_entrypoint_knows_exactly_the_settings():
    known = re.search(
        r'^KNOWN="([^"]*)"', (DOCKER / "entrypoint.sh").read_text(), re.MULTILINE | re.DOTALL
    ).group(1)
    assert set(known.replace("\\\n", " ").split()) == {n.upper() for n in FIELDS} | {"LOG_LEVEL"}


# ---- healthcheck.py against a real HTTP server on 127.0.0.1 ------------------------------------------------
@pytest.fixture
def healthz():
    """A stdlib server whose /healthz answers what the test puts in `reply` (status code, body bytes)."""
    reply: dict = {"code": 200, "body": b"{}", "paths": []}

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self):
            reply["paths"].append(self.path)
            self.send_response(reply["code"])
            self.send_header("Content-Type", "application/json")
            self.end_headers()
            self.wfile.write(reply["body"])

        def log_message(self, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    reply["port"] = str(server.server_address[1])
    yield reply
    server.shutdown()
    server.server_close()
    thread.join(5)


def check(port: str, **env: str) -> subprocess.CompletedProcess:
    return run(
        [sys.executable, str(DOCKER / "healthcheck.py")],
        env={"PATH": os.environ["PATH"], "VOXCAST_PORT": port, **env},
    )


def test_healthcheck_is_healthy_only_on_status_ok(healthz):
    healthz["body"] = json.dumps(
        {
            "status": "ok",
            "gl_renderer": "llvmpipe (LLVM 15.0.6, 256 bits)",
            "gl_version": "4.5 (Core Profile) Mesa 22.3.6",
        }
    ).encode()
    # An HTTP proxy in the environment must not take the loopback check elsewhere.
    ok = check(healthz["port"], http_proxy="http://127.0.0.1:9", HTTP_PROXY="http://127.0.0.1:9")
    assert ok.returncode == 0 and "llvmpipe" in ok.stdout, ok
    assert healthz["paths"] == ["/healthz"]


@pytest.mark.parametrize(
    "code, body, reason",
    [
        (503, {"status": "degraded", "detail": "GL context not up"}, "GL context not up"),
        (200, {"status": "degraded"}, "'degraded'"),
        (200, {"status": "starting"}, "'starting'"),
        (500, b"<html>oops</html>", "not JSON"),
        (200, [1, 2], "not an object"),
    ],
)
def test_healthcheck_is_unhealthy_otherwise(healthz, code, body, reason):
    healthz["code"], healthz["body"] = code, body if isinstance(body, bytes) else json.dumps(body).encode()
    out = check(healthz["port"])
    assert out.returncode == 1 and out.stdout.startswith("unhealthy:") and reason in out.stdout, out


def test_healthcheck_without_a_server_or_with_a_bad_port():
    with socket.socket() as s:  # a port that was free a moment ago: nobody listens there
        s.bind(("127.0.0.1", 0))
        free = str(s.getsockname()[1])
    out = check(free)
    assert out.returncode == 1 and "no answer" in out.stdout, out
    out = check("80a")
    assert out.returncode == 1 and "not a port number" in out.stdout, out


# ---- the real thing, minus the container: entrypoint -> voxcast serve -> healthcheck --------------------
def test_the_entrypoints_flags_are_the_real_clis():
    help_text = subprocess.run(
        [str(Path(sys.executable).parent / "voxcast"), "serve", "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    flags = re.findall(r'(--[a-z-]+) "\$', (DOCKER / "entrypoint.sh").read_text())
    assert flags == ["--host", "--port", "--data", "--log-level"]
    for flag in flags:
        assert f"{flag} " in help_text, flag


@pytest.mark.gl
def test_entrypoint_starts_the_real_service_and_the_healthcheck_sees_its_renderer(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = str(s.getsockname()[1])
    env = {
        "PATH": f"{Path(sys.executable).parent}:/usr/sbin:/usr/bin:/sbin:/bin",
        "HOME": str(tmp_path),
        "VOXCAST_HOST": "127.0.0.1",
        "VOXCAST_PORT": port,
        "VOXCAST_DATA_DIR": str(tmp_path / "d"),
        "VOXCAST_DEMO_VOLUME": "false",
    }
    log = tmp_path / "log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [str(DOCKER / "entrypoint.sh")], env=env, stdout=out, stderr=subprocess.STDOUT
        )
    try:
        for _ in range(120):
            health = check(port)
            if health.returncode == 0 or proc.poll() is not None:
                break
            threading.Event().wait(0.25)
        assert health.returncode == 0, (health.stdout, log.read_text())
        renderer = health.stdout.removeprefix("ok: ").split(" | ")[0]
        assert f"GL context: {renderer} |" in log.read_text()
    finally:
        proc.terminate()  # the entrypoint exec'd: this SIGTERM reaches the server itself
        # uvicorn shuts down gracefully, then re-raises the signal: death by SIGTERM (143 in Docker) is normal
        assert proc.wait(timeout=20) in (0, -signal.SIGTERM), log.read_text()
    assert "Application shutdown complete" in log.read_text()
