"""docker-compose.yml: valid by the Compose Specification's schema, and wired as documented.

No Docker engine runs here, so the file is checked with the specification's own JSON
schema (pinned asset, from the docker-compose 1.29.2 wheel) plus the wiring the
README promises: camera into the analyzer, the analyzer publishing through the broker
by service name, both synthesizers in the broker's queue group, ports and output folders mapped;
and the image (.docker/Dockerfile) statically: it carries the viewer page's npm packages.
"""

from __future__ import annotations

import json
import re
import warnings
from pathlib import PurePosixPath

import jsonschema
import pytest
import yaml

from lab.assets import asset_path
from protocol.asset_dir import PROJECT_ROOT as ROOT


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


@pytest.fixture(scope="module")
def validator() -> jsonschema.Validator:
    schema = json.loads(asset_path("compose_spec.json").read_text())
    with warnings.catch_warnings():  # the schema names draft 2019-09; its keywords are all draft-7
        warnings.simplefilter("ignore")
        return jsonschema.Draft7Validator(schema)


def test_compose_file_is_valid_by_the_specification(compose, validator):
    errors = sorted(validator.iter_errors(compose), key=str)
    assert not errors, [e.message for e in errors]


def test_the_schema_really_rejects_a_broken_file(compose, validator):
    broken = json.loads(json.dumps(compose))
    broken["services"]["analyzer"]["devices"] = "/dev/video0"  # must be a list
    broken["services"]["synthesizer"]["bogus_key"] = 1
    messages = [e.message for e in validator.iter_errors(broken)]
    assert any("is not of type 'array'" in m for m in messages)
    assert any("bogus_key" in m for m in messages)


def test_services_are_wired_as_documented(compose):
    services = compose["services"]
    assert set(services) == {"nats", "analyzer", "synthesizer", "synthesizer-2"}
    ours = {k: v for k, v in services.items() if k != "nats"}
    for svc in ours.values():  # built from this repository, one Dockerfile
        assert svc["build"]["context"] == "."
        assert (ROOT / svc["build"]["dockerfile"]).is_file()
    analyzer, synthesizer = services["analyzer"], services["synthesizer"]
    assert any(d.split(":")[0] == "/dev/video0" for d in analyzer["devices"])
    # the analyzer publishes through the broker, by service name, on the port its config listens on
    broker = analyzer["environment"]["NINEBYTE_PUBLISH"]
    assert broker.startswith("nats://nats:")
    conf = services["nats"]["volumes"][0].split(":")
    assert (ROOT / conf[0]).is_file() and conf[1] in services["nats"]["command"]
    listen = re.search(r"^listen: [0-9.]+:(\d+)$", (ROOT / conf[0]).read_text(), re.M).group(1)
    assert broker.rsplit(":", 1)[1] == listen
    assert any(p.rsplit(":", 1)[-1] == listen for p in services["nats"]["ports"])
    for name in ("synthesizer", "synthesizer-2"):  # both synthesizers in the broker's queue group
        svc = services[name]
        assert svc["environment"]["NINEBYTE_NATS"] == broker and "nats" in svc["depends_on"]
        out = svc["environment"]["NINEBYTE_OUT"]
        assert any(v.split(":")[1] == out for v in svc["volumes"])
    assert "nats" in analyzer["depends_on"]
    # the first synthesizer still takes direct TCP sessions, its port mapped
    listen_port = synthesizer["environment"]["NINEBYTE_LISTEN"].rsplit(":", 1)[1]
    assert any(p.rsplit(":", 1)[-1] == listen_port for p in synthesizer["ports"])
    # and serves the browser viewer, its port mapped
    web_port = synthesizer["environment"]["NINEBYTE_WEB"].rsplit(":", 1)[1]
    assert any(p.rsplit(":", 1)[-1] == web_port for p in synthesizer["ports"])


def test_the_environment_compose_sets_is_what_the_programs_read(compose, monkeypatch):
    """Each NINEBYTE_* variable docker-compose.yml sets changes the parsed configuration."""
    from analyzer.cli import build_parser as analyzer_parser
    from synthesizer.__main__ import build_parser as synthesizer_parser

    synth_env = compose["services"]["synthesizer"]["environment"]
    for k, v in synth_env.items():
        monkeypatch.setenv(k, str(v))
    args = synthesizer_parser().parse_args(["serve"])
    assert args.listen == ("0.0.0.0", int(synth_env["NINEBYTE_LISTEN"].rsplit(":", 1)[1]))
    assert str(args.out) == synth_env["NINEBYTE_OUT"]
    assert args.preview == ("0.0.0.0", int(synth_env["NINEBYTE_PREVIEW"].rsplit(":", 1)[1]))
    assert args.web == ("0.0.0.0", int(synth_env["NINEBYTE_WEB"].rsplit(":", 1)[1]))
    assert args.token_file == synth_env["NINEBYTE_TOKEN_FILE"]
    assert str(args.nats) == synth_env["NINEBYTE_NATS"] and args.nats_token_file == synth_env["NINEBYTE_TOKEN_FILE"]
    for k in synth_env:
        monkeypatch.delenv(k)
    second = compose["services"]["synthesizer-2"]["environment"]
    for k, v in second.items():
        monkeypatch.setenv(k, str(v))
    args = synthesizer_parser().parse_args(["serve"])
    assert args.listen is None and str(args.nats) == second["NINEBYTE_NATS"]
    assert args.nats_token_file == synth_env["NINEBYTE_TOKEN_FILE"]  # one secret: the broker's token if it asks

    analyzer_env = compose["services"]["analyzer"]["environment"]
    for k, v in analyzer_env.items():
        monkeypatch.setenv(k, str(v))
    args = analyzer_parser().parse_args([])
    assert args.source == analyzer_env["NINEBYTE_SOURCE"]
    assert args.publish == analyzer_env["NINEBYTE_PUBLISH"]
    assert args.record == analyzer_env["NINEBYTE_RECORD"]
    assert args.token_file == analyzer_env["NINEBYTE_TOKEN_FILE"]
    # and a flag still wins over its variable
    assert analyzer_parser().parse_args(["--connect", "elsewhere:1"]).connect == "elsewhere:1"


def test_the_services_share_the_token_the_open_synthesizer_requires(compose):
    """The synthesizer listens beyond loopback inside its container: without the token it would refuse
    to start; both services read the same secret file."""
    from synthesizer.access import Access, refusal

    services = compose["services"]
    synth_env = services["synthesizer"]["environment"]
    listeners = {"--listen": synth_env["NINEBYTE_LISTEN"].rsplit(":", 1)[0],
                 "--preview": synth_env["NINEBYTE_PREVIEW"].rsplit(":", 1)[0]}
    assert refusal(listeners, Access()) is not None  # the door is open beyond loopback ...
    assert refusal({"--web": synth_env["NINEBYTE_WEB"].rsplit(":", 1)[0]}, Access()) is not None
    secret = compose["secrets"]["ninebyte_token"]["file"]
    for name in ("synthesizer", "analyzer"):  # ... and both ends hold the same key to it
        svc = services[name]
        assert "ninebyte_token" in svc["secrets"]
        assert svc["environment"]["NINEBYTE_TOKEN_FILE"] == "/run/secrets/ninebyte_token"
    assert secret.startswith("./out/")  # out/ is ignored by git: the token is never committed



def dockerfile_stages(text: str) -> dict[str, list[tuple[str, list[str], str]]]:
    """Stage name (or its index) -> its instructions as (INSTRUCTION, arguments, the WORKDIR it runs in);
    line continuations joined, comments dropped."""
    stages: dict[str, list[tuple[str, list[str], str]]] = {}
    current, workdir = "", "/"
    for line in text.replace("\\\n", " ").splitlines():
        instruction, *args = line.split() or ["#"]
        if instruction.startswith("#"):
            continue
        if instruction == "FROM":
            current, workdir = args[2] if len(args) == 3 and args[1].upper() == "AS" else str(len(stages)), "/"
            stages[current] = []
        elif instruction == "WORKDIR":
            workdir = str(PurePosixPath(workdir, args[0]))
        stages[current].append((instruction, args, workdir))
    return stages


def test_the_image_carries_the_viewer_page_s_npm_packages():
    """`serve --web` (NINEBYTE_WEB in compose) serves three.js and nats.ws from synthesizer/web/node_modules:
    the image gets them from a stage that runs `npm ci` on the committed lockfile (its sha512 checks),
    not from whatever a developer has installed (.dockerignore keeps that out of the build context)."""
    from synthesizer.web import files

    stages = dockerfile_stages((ROOT / ".docker" / "Dockerfile").read_text())
    *_, final = stages.values()
    project = next(wd for op, args, wd in final if op == "COPY" and args == ["protocol", "protocol"])  # the image's root
    served = PurePosixPath(project, files.THREE_DIR.parent.relative_to(ROOT).as_posix())  # .../synthesizer/web/node_modules
    copied = [(args[0].removeprefix("--from="), PurePosixPath(args[1]), PurePosixPath(wd, args[2]))
              for op, args, wd in final if op == "COPY" and args[0].startswith("--from=")]
    sources = [(stage, source) for stage, source, dest in copied if dest == served]
    assert len(sources) == 1, f"{served} is not copied from a build stage"
    stage, source = sources[0]
    npm_ci = [(args, wd) for op, args, wd in stages[stage] if op == "RUN" and "npm ci" in " ".join(args)]
    lockfile = [wd for op, args, wd in stages[stage] if op == "COPY" and "synthesizer/web/package-lock.json" in args]
    assert len(npm_ci) == 1 and lockfile, f"stage {stage} does not run npm ci on the committed lockfile"
    args, npm_dir = npm_ci[0]
    assert lockfile == [npm_dir] and source == PurePosixPath(npm_dir, "node_modules")
    assert "--omit=dev" in args  # the tests' glTF validator is not the server's
    assert "**/node_modules" in (ROOT / ".dockerignore").read_text().split()


def test_the_image_carries_the_built_face():
    """The image builds the synthesizer's face into its cache once the code and the tracker's bundle are in,
    so a container's render workers read it (synthesizer.face_cache) instead of building it at each start;
    a developer's own cache stays out of the build context."""
    stages = dockerfile_stages((ROOT / ".docker" / "Dockerfile").read_text())
    *_, final = stages.values()
    steps = [" ".join(args) for op, args, wd in final]
    code = max(i for i, (op, args, wd) in enumerate(final) if op == "COPY" and args[-1] in ("synthesizer", "protocol"))
    fetch = next(i for i, step in enumerate(steps) if "lab.assets fetch face_landmarker.task" in step)
    build = [i for i, (op, args, wd) in enumerate(final) if op == "RUN" and "default_face_model()" in " ".join(args)]
    assert build and build[0] > max(code, fetch)
    assert ".cache" in (ROOT / ".dockerignore").read_text().split()
