"""deploy/: the files others stand the service up with, checked as far as the tools installed here allow
(no Docker engine, no Helm): the instance configuration against Dagster's own schema (and its documented run
launcher alternatives against their integrations' schemas), docker-compose.yaml against the Compose
specification's JSON schema (and ``docker compose config`` / ``docker-compose config`` when a client can
parse it), the Helm values against the chart's values schema, the Dockerfile's inputs and command.
``dagster definitions validate`` with the deploy instance needs PostgreSQL: test_production.py runs it."""

from __future__ import annotations

import copy
import json
import re
import shutil
import subprocess
from pathlib import Path

import jsonschema
import pytest
import yaml
from dagster._core.instance.config import dagster_instance_config

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy"
ENV = {"DAGSTER_PG_URL": "postgresql://dagster:secret@db.example:5432/dagster", "DAGSTER_COMPUTE_LOGS_BUCKET": "b"}


def _commented_block(text: str, title: str) -> dict:
    """The YAML snippet documented in comments under the line naming ``title`` (``#   title ...``)."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"#   {title}"))
    block = []
    for line in lines[start + 1 :]:
        if not line.startswith("#     "):
            if block:
                break
            continue
        block.append(line[len("#   ") :])
    return yaml.safe_load("\n".join(block))


def test_instance_config_is_valid_for_dagster_with_postgres_queue_pools_and_s3_logs(monkeypatch):
    for key, value in ENV.items():
        monkeypatch.setenv(key, value)
    config, custom_class = dagster_instance_config(str(DEPLOY), "dagster.yaml")
    assert custom_class is None
    assert config["storage"] == {"postgres": {"postgres_url": {"env": "DAGSTER_PG_URL"}}}
    assert config["run_coordinator"]["class"] == "QueuedRunCoordinator"
    assert config["concurrency"]["pools"] == {"granularity": "run", "default_limit": 2}
    assert config["run_launcher"]["class"] == "DefaultRunLauncher"
    assert config["compute_logs"]["class"] == "S3ComputeLogManager"


@pytest.mark.parametrize("launcher", ["DockerRunLauncher"])
def test_documented_run_launcher_alternative_validates_against_its_integration(launcher, monkeypatch, tmp_path):
    for key, value in ENV.items():
        monkeypatch.setenv(key, value)
    text = (DEPLOY / "dagster.yaml").read_text()
    config = yaml.safe_load(text)
    config.update(_commented_block(text, launcher))
    assert config["run_launcher"]["class"] == launcher
    (tmp_path / "dagster.yaml").write_text(yaml.safe_dump(config))
    validated, _ = dagster_instance_config(str(tmp_path), "dagster.yaml")
    from dagster._config import process_config
    from dagster_docker import DockerRunLauncher

    result = process_config(DockerRunLauncher.config_type(), validated["run_launcher"]["config"])
    assert result.success, result.errors


def test_workspace_names_the_code_server_of_the_compose_file():
    from dagster._core.workspace.config_schema import ensure_workspace_config

    workspace = yaml.safe_load((DEPLOY / "workspace.yaml").read_text())
    ensure_workspace_config(workspace, str(DEPLOY / "workspace.yaml"))
    server = workspace["load_from"][0]["grpc_server"]
    compose = yaml.safe_load((DEPLOY / "docker-compose.yaml").read_text())
    assert server["host"] in compose["services"]
    assert str(server["port"]) in " ".join(compose["services"]["code-server"]["healthcheck"]["test"])
    assert f'"-p", "{server["port"]}"' in (DEPLOY / "Dockerfile").read_text()


def test_compose_file_follows_the_compose_specification_and_runs_the_five_services():
    compose = yaml.safe_load((DEPLOY / "docker-compose.yaml").read_text())
    schema = json.loads((DEPLOY / "schemas" / "compose-spec.json").read_text())
    jsonschema.Draft7Validator(schema).validate(compose)  # the specification's own draft
    services = compose["services"]
    assert {"postgres", "minio", "code-server", "webserver", "daemon"} <= set(services)
    for name in ("code-server", "webserver", "daemon"):  # one image, the production instance's environment
        env = services[name]["environment"]
        assert env["DAGSTER_PG_URL"].startswith("postgresql://") and env["PROGRESS_PIPELINE_LAKE"].startswith("s3://")
        assert env["AWS_ENDPOINT_URL"] == "http://minio:9000"
    assert services["code-server"]["build"]["dockerfile"] == "deploy/Dockerfile"
    assert "version enable" in services["minio-buckets"]["command"][0]  # bucket versioning: the lake's backup


def _compose_client() -> list[str] | None:
    """``docker compose`` (the plugin) or ``docker-compose`` when one is installed and answers."""
    for cmd in (["docker", "compose"], ["docker-compose"]):
        if shutil.which(cmd[0]):
            probe = subprocess.run([*cmd, "version"], capture_output=True, text=True, timeout=60)
            if probe.returncode == 0:
                return cmd
    return None


@pytest.mark.skipif(_compose_client() is None, reason="no compose client here (docker without its compose plugin)")
def test_compose_client_parses_the_file_when_one_is_installed():
    cmd = [*_compose_client(), "-f", str(DEPLOY / "docker-compose.yaml"), "config", "-q"]
    result = subprocess.run(cmd, capture_output=True, text=True, cwd=DEPLOY, timeout=120)
    assert result.returncode == 0, result.stderr


# Helm merges the values file into the chart's defaults (maps key by key) and then validates; lists replace the
# defaults whole. So a values file alone must satisfy `required` only inside list items.
LIST_ITEMS = {"UserDeployment", "TagConcurrencyLimit", "Server"}


def _without_merged_required(schema: dict) -> dict:
    schema = copy.deepcopy(schema)
    schema.pop("required", None)
    for name, definition in schema["definitions"].items():
        if name not in LIST_ITEMS:
            definition.pop("required", None)
    return schema


def test_helm_values_follow_the_chart_schema_with_k8s_run_launcher_and_user_code():
    values = yaml.safe_load((DEPLOY / "helm" / "values.yaml").read_text())
    schema = json.loads((DEPLOY / "schemas" / "dagster-helm-values.schema.json").read_text())
    jsonschema.validate(values, _without_merged_required(schema))
    assert values["runLauncher"]["type"] == "K8sRunLauncher"
    (deployment,) = values["dagster-user-deployments"]["deployments"]
    assert deployment["codeServerArgs"] == ["-m", "progress_pipeline.orchestration.definitions", "-a", "defs"]
    assert values["additionalInstanceConfig"]["concurrency"]["pools"]["granularity"] == "run"
    # a misspelt key is caught: the check is not vacuous
    broken = copy.deepcopy(values)
    broken["runLauncher"]["config"]["k8sRunLauncher"]["envSecret"] = []
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(broken, _without_merged_required(schema))


def test_helm_instance_additions_are_valid_dagster_instance_config(tmp_path, monkeypatch):
    """What the chart appends to the instance it writes (additionalInstanceConfig), with the chart's queue and
    storage: Dagster accepts it (a run queue limit in both places would be refused)."""
    values = yaml.safe_load((DEPLOY / "helm" / "values.yaml").read_text())
    for key, value in ENV.items():
        monkeypatch.setenv(key, value)
    instance = {
        "storage": {"postgres": {"postgres_url": {"env": "DAGSTER_PG_URL"}}},
        "run_coordinator": {"module": "dagster.core.run_coordinator", "class": "QueuedRunCoordinator", "config": {}},
        **values["additionalInstanceConfig"],
    }
    (tmp_path / "dagster.yaml").write_text(yaml.safe_dump(instance))
    config, _ = dagster_instance_config(str(tmp_path), "dagster.yaml")
    assert config["concurrency"]["runs"]["max_concurrent_runs"] == 32


def test_dockerfile_copies_what_exists_and_serves_the_definitions():
    text = (DEPLOY / "Dockerfile").read_text()
    for line in re.findall(r"^COPY (.+)$", text, flags=re.MULTILINE):
        *sources, _dest = line.split()
        for source in sources:
            assert (REPO / source).exists(), source
    ignore = (DEPLOY / "Dockerfile.dockerignore").read_text()
    for needed in ("pyproject.toml", "progress_pipeline/**", "deploy/dagster.yaml", "deploy/workspace.yaml"):
        assert f"!{needed}" in ignore
    assert '"-m", "progress_pipeline.orchestration.definitions", "-a", "defs"' in text
    assert 'pip install --no-cache-dir ".[deploy]"' in text
    from progress_pipeline.orchestration import definitions

    assert callable(definitions.defs)
