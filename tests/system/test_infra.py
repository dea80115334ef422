"""infra/: Ray's tested version pinned once (constraints.txt; pyproject.toml states a range holding it) and the
same version everywhere, manifests that parse, job paths that exist, the same torch pin in the image as in
the constraints, and an image whose dependencies are a layer before the code."""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path
from typing import Any

import pytest
import yaml

from mapper_pbt.config import load_config

ROOT = Path(__file__).resolve().parents[2]
INFRA = ROOT / "infra"
DOCKERFILE = INFRA / "Dockerfile"
LAUNCHER = INFRA / "cluster.yaml"
RAYCLUSTER = INFRA / "kuberay" / "raycluster.yaml"
RAYJOB = INFRA / "kuberay" / "rayjob.yaml"
MANIFESTS = sorted(INFRA.rglob("*.yaml"))
INFRA_FILES = sorted(p for p in INFRA.rglob("*") if p.is_file())

#: Every way a Ray version is written in infra/: base image tag, KubeRay rayVersion, the project image's
#: tag suffix (<project version>-ray<ray version>), and pip requirements.
RAY_VERSION_PATTERNS = [
    r"rayproject/ray:(\d+\.\d+\.\d+)",
    r"rayVersion:\s*[\"']?(\d+\.\d+\.\d+)",
    r"-ray(\d+\.\d+\.\d+)",
    r"\bray(?:\[[\w,]+\])?==(\d+\.\d+\.\d+)",
]


def pyproject() -> dict[str, Any]:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def pinned(name: str) -> str:
    """The exact version ``name==X`` of constraints.txt (exactly one entry)."""
    lines = [line.strip() for line in (ROOT / "constraints.txt").read_text().splitlines()
             if line.strip() and not line.startswith("#")]
    entries = [line for line in lines if re.match(rf"{name}(\[|=)", line, flags=re.IGNORECASE)]
    assert len(entries) == 1, f"{name} appears {len(entries)} times in constraints.txt: {entries}"
    match = re.fullmatch(rf"{name}(?:\[[\w,]+\])?==(\d+\.\d+\.\d+)", entries[0], flags=re.IGNORECASE)
    assert match, f"{entries[0]!r} is not an exact pin {name}==X.Y.Z"
    return match.group(1)


def dependency(name: str) -> str:
    """The one [project] dependency entry of ``name`` in pyproject.toml."""
    dependencies = pyproject()["project"]["dependencies"]
    entries = [d for d in dependencies if re.match(rf"{name}(\[|=|<|>|~|!|\s|$)", d)]
    assert len(entries) == 1, f"{name} appears {len(entries)} times in [project] dependencies: {entries}"
    return entries[0]


RAY = pinned("ray")
PROJECT_IMAGE_TAG = f"{pyproject()['project']['version']}-ray{RAY}"


def documents(path: Path) -> list[dict[str, Any]]:
    return [doc for doc in yaml.safe_load_all(path.read_text()) if doc is not None]


def find(documents_: list[dict[str, Any]], kind: str) -> dict[str, Any]:
    found = [doc for doc in documents_ if doc.get("kind") == kind]
    assert len(found) == 1, f"expected one {kind}, found {len(found)}"
    return found[0]


def images(tree: Any) -> list[str]:
    """Every ``image:`` value anywhere in a manifest."""
    if isinstance(tree, dict):
        return [v for k, v in tree.items() if k == "image"] + [i for v in tree.values() for i in images(v)]
    if isinstance(tree, list):
        return [i for v in tree for i in images(v)]
    return []


def test_ray_and_torch_are_ranges_in_pyproject_that_hold_the_pins() -> None:
    from packaging.requirements import Requirement

    assert RAY == "2.60.0"
    for name in ("ray", "torch"):
        requirement = Requirement(dependency(name))
        assert "==" not in str(requirement.specifier), f"{requirement}: a range, so it installs beside others"
        assert requirement.specifier.contains(pinned(name)), f"{requirement} excludes the tested {pinned(name)}"


def test_make_and_the_image_install_with_the_constraints() -> None:
    assert "-c constraints.txt" in (ROOT / "Makefile").read_text()
    assert "make test" in (ROOT / ".ci" / "run").read_text()
    text = DOCKERFILE.read_text()
    lines = text.splitlines()
    first = lambda pattern: next(i for i, line in enumerate(lines) if re.search(pattern, line))  # noqa: E731
    # Dependencies in a layer before the code: a code change rebuilds only the layers after it.
    assert first(r"pip install .*-c constraints\.txt -r ") < first(r"^COPY .*mapper_pbt/")
    assert first(r"^COPY .*constraints\.txt") < first(r"pip install .*-c constraints\.txt -r ")
    users = re.findall(r"^USER\s+(\S+)", text, flags=re.MULTILINE)
    assert users and users[-1] not in ("root", "0"), "the image runs as a non-root user"
    assert first(r"warm_kernels") > first(r"^COPY .*mapper_pbt/")  # kernels compiled at build time
    ignored = (ROOT / ".dockerignore").read_text().split()
    assert {".git", ".venv", "results"} <= set(ignored)


def test_the_installed_ray_is_the_pinned_one() -> None:
    import ray

    assert ray.__version__ == RAY


@pytest.mark.parametrize("path", INFRA_FILES, ids=lambda p: str(p.relative_to(INFRA)))
def test_every_ray_version_in_infra_is_the_pin(path: Path) -> None:
    text = path.read_text()
    for pattern in RAY_VERSION_PATTERNS:
        for match in re.finditer(pattern, text):
            line = text.count("\n", 0, match.start()) + 1
            where = f"{path.relative_to(ROOT)}:{line}"
            assert match.group(1) == RAY, f"{where}: Ray {match.group(1)}, but pyproject.toml pins {RAY}"


@pytest.mark.parametrize("path", [DOCKERFILE, LAUNCHER, RAYCLUSTER, RAYJOB], ids=lambda p: p.name)
def test_each_deployment_file_names_the_ray_version(path: Path) -> None:
    text = path.read_text()
    assert any(re.search(pattern, text) for pattern in RAY_VERSION_PATTERNS), path.name


def test_dockerfile_builds_on_the_pinned_ray_image() -> None:
    text = DOCKERFILE.read_text()
    bases = re.findall(r"^FROM\s+(\S+)", text, flags=re.MULTILINE)
    assert bases == [f"rayproject/ray:{RAY}-py311-cpu"]
    minimum = re.search(r">=\s*3\.(\d+)", pyproject()["project"]["requires-python"])
    assert minimum and 11 >= int(minimum.group(1)), "the image's Python 3.11 must satisfy requires-python"
    assert re.search(r"^ENV\s+OMP_NUM_THREADS=1\b", text, flags=re.MULTILINE)
    assert re.search(r"pip install[^\n]*\s\.(\s|$)", text), "the image installs the project (pip install .)"


def test_dockerfile_torch_pin_is_the_projects() -> None:
    text = DOCKERFILE.read_text()
    pins = re.findall(r"torch==([\w.+]+)", text)
    assert pins and set(pins) == {pinned("torch")}
    assert "download.pytorch.org/whl/cpu" in text  # the CPU build, not PyPI's CUDA one


@pytest.mark.parametrize("path", MANIFESTS, ids=lambda p: str(p.relative_to(INFRA)))
def test_every_manifest_parses(path: Path) -> None:
    assert documents(path), f"{path.name} has no YAML document"


@pytest.mark.subprocess
def test_cluster_launcher_config() -> None:
    (config,) = documents(LAUNCHER)
    assert config["provider"]["type"] == "aws"
    assert config["docker"]["image"].endswith(f"/mapper-pbt:{PROJECT_IMAGE_TAG}")
    assert "-e RAY_AUTH_MODE=token" in config["docker"]["run_options"]
    for key in ("head_start_ray_commands", "worker_start_ray_commands"):
        assert any("RAY_AUTH_MODE=token ray start" in command for command in config[key]), key
    assert "~/.ray/auth_token" in config["file_mounts"]  # the token reaches every node
    head = config["available_node_types"][config["head_node_type"]]
    workers = [t for name, t in config["available_node_types"].items() if name != config["head_node_type"]]
    assert head["resources"].get("CPU") == 0 and workers


def test_cluster_launcher_config_follows_rays_schema() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    import ray

    schema = json.loads((Path(ray.__file__).parent / "autoscaler" / "ray-schema.json").read_text())
    (config,) = documents(LAUNCHER)
    jsonschema.validate(config, schema)


def kuberay_cluster_spec(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    docs = documents(path)
    for doc in docs:
        if doc.get("kind") in {"RayCluster", "RayJob"}:
            assert doc["apiVersion"] == "ray.io/v1", path.name
    if path == RAYJOB:
        job = find(docs, "RayJob")
        return job, job["spec"]["rayClusterSpec"]
    cluster = find(docs, "RayCluster")
    return cluster, cluster["spec"]


@pytest.mark.parametrize("path", [RAYCLUSTER, RAYJOB], ids=lambda p: p.name)
@pytest.mark.subprocess
def test_kuberay_manifests_pin_ray_enable_tokens_and_use_the_project_image(path: Path) -> None:
    resource, spec = kuberay_cluster_spec(path)
    assert spec["rayVersion"] == RAY
    assert spec["authOptions"]["mode"] == "token"
    assert spec["authOptions"]["secretName"]
    found = images(resource)
    assert len(found) >= 2  # head and workers
    assert all(image.endswith(f"/mapper-pbt:{PROJECT_IMAGE_TAG}") for image in found), found
    claims = [doc for doc in documents(path) if doc.get("kind") == "PersistentVolumeClaim"]
    assert claims and "ReadWriteMany" in claims[0]["spec"]["accessModes"]  # members on every pod write


@pytest.mark.subprocess
def test_rayjob_runs_the_cluster_job_with_the_submission_id_as_run_id() -> None:
    job, _ = kuberay_cluster_spec(RAYJOB)
    entrypoint = job["spec"]["entrypoint"]
    assert entrypoint.startswith("mapper-pbt train jobs/cluster.yaml ")
    assert "--run-id $(RAY_JOB_SUBMISSION_ID)" in entrypoint
    assert job["spec"].get("submissionMode", "K8sJobMode") == "K8sJobMode"  # where $(...) is expanded
    assert "--output /mnt/results" in entrypoint


def referenced_jobs() -> set[str]:
    return {match for path in INFRA_FILES
            for match in re.findall(r"(?<![\w/.-])jobs/[\w./-]+\.yaml", path.read_text())}


def test_infra_refers_to_job_files() -> None:
    assert "jobs/cluster.yaml" in referenced_jobs()


@pytest.mark.parametrize("job", sorted(referenced_jobs()))
def test_every_job_path_in_infra_exists_and_loads(job: str) -> None:
    path = ROOT / job
    assert path.is_file(), f"infra/ refers to {job}, which does not exist"
    load_config(path)


def test_the_test_clusters_token_file_is_made_once_and_never_rewritten(tmp_path):
    """tests/servers.ensure_ray_token: on a fresh machine `ray start` needs a token file before any ray.init()
    has made one; it is made where RAY_AUTH_TOKEN_PATH says, 64 hex characters, private, and a second call (or
    another test process) keeps the first token."""
    import stat

    from servers import ensure_ray_token

    env = {"RAY_AUTH_TOKEN_PATH": str(tmp_path / "ray" / "auth_token"), "HOME": str(tmp_path / "home")}
    path = ensure_ray_token(env)
    token = path.read_text()
    assert path == tmp_path / "ray" / "auth_token" and re.fullmatch(r"[0-9a-f]{64}", token)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert ensure_ray_token(env).read_text() == token
    assert sorted(p.name for p in path.parent.iterdir()) == ["auth_token"]  # no draft left behind
    assert ensure_ray_token({"HOME": str(tmp_path / "home")}) == tmp_path / "home" / ".ray" / "auth_token"
