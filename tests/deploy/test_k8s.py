"""Kubernetes manifests: every file validated offline against the API schemas
(kubernetes-validate, strict), the base, batch and production kustomizations rendered with
kustomize_lite (and compared with `kubectl kustomize` where that exists), and the operational
properties the issue asks for checked on the rendered objects."""

from __future__ import annotations

import subprocess

import kubernetes_validate
import pytest
import yaml

import kustomize_lite
from conftest import ROOT, tool

K8S = ROOT / "k8s"
# The oldest and newest API versions the manifests are meant for (Indexed Job's
# backoffLimitPerIndex and podFailurePolicy are on by default from 1.29).
VERSIONS = ["1.30.0", "1.37.0"]
KUSTOMIZATIONS = ["base", "batch", "overlays/production"]
MANIFESTS = sorted(p for p in K8S.rglob("*.yaml") if p.name != "kustomization.yaml")


def validate(doc: dict, where: str) -> None:
    for version in VERSIONS:
        try:
            kubernetes_validate.validate(doc, version, strict=True)
        except kubernetes_validate.ValidationError as err:
            pytest.fail(f"{where} {doc['kind']}/{doc['metadata']['name']} on {version}: {err.message} at {list(err.path)}")


@pytest.mark.parametrize("path", MANIFESTS, ids=lambda p: str(p.relative_to(K8S)))
def test_manifest_validates(path):
    docs = kustomize_lite.load_docs(path)
    assert docs, path
    for doc in docs:
        if "patch" in path.name:
            continue  # partial objects by design; validated once merged (below)
        validate(doc, str(path))


@pytest.mark.parametrize("kust", KUSTOMIZATIONS)
def test_rendered_kustomization_validates(kust):
    for doc in kustomize_lite.render(K8S / kust):
        validate(doc, f"rendered {kust}")


@pytest.mark.parametrize("kust", KUSTOMIZATIONS)
def test_renderer_agrees_with_kubectl_kustomize(kust):
    kubectl = tool("kubectl") or tool("kustomize")
    if kubectl is None:
        pytest.skip("no kubectl / kustomize binary: kustomize_lite alone renders")
    cmd = [kubectl, "kustomize", str(K8S / kust)] if kubectl.endswith("kubectl") else [kubectl, "build", str(K8S / kust)]
    result = subprocess.run(cmd, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    theirs = kustomize_lite.by_identity([d for d in yaml.safe_load_all(result.stdout) if d])
    ours = kustomize_lite.by_identity(kustomize_lite.render(K8S / kust))
    assert ours == theirs


def objects(kust: str) -> dict:
    return {(d["kind"], d["metadata"]["name"]): d for d in kustomize_lite.render(K8S / kust)}


def container(obj: dict) -> dict:
    return obj["spec"]["template"]["spec"]["containers"][0]


def test_deployment_probes_security_and_grace():
    objs = objects("base")
    deploy = objs[("Deployment", "facedit")]
    pod, main = deploy["spec"]["template"]["spec"], container(deploy)
    assert main["readinessProbe"]["httpGet"]["path"] == "/readyz"
    assert main["livenessProbe"]["httpGet"]["path"] == "/healthz"
    assert main["startupProbe"]["httpGet"]["path"] == "/readyz"
    assert main["resources"]["requests"] and main["resources"]["limits"]
    assert pod["securityContext"]["runAsNonRoot"] and pod["securityContext"]["runAsUser"] != 0
    assert main["securityContext"]["readOnlyRootFilesystem"] and not main["securityContext"]["allowPrivilegeEscalation"]
    config = objs[("ConfigMap", "facedit-config")]["data"]
    pre_stop = int(main["lifecycle"]["preStop"]["exec"]["command"][-1])
    drain = pre_stop + int(config["FACEDIT_REQUEST_TIMEOUT_SECS"]) + int(config["FACEDIT_SHUTDOWN_GRACE_SECS"])
    assert pod["terminationGracePeriodSeconds"] > drain
    assert "replicas" not in deploy["spec"], "replicas belong to the HPA"


def test_selectors_find_the_pods():
    objs = objects("base")
    labels = objs[("Deployment", "facedit")]["spec"]["template"]["metadata"]["labels"]
    selectors = [
        objs[("Service", "facedit")]["spec"]["selector"],
        objs[("PodDisruptionBudget", "facedit")]["spec"]["selector"]["matchLabels"],
        objs[("NetworkPolicy", "facedit")]["spec"]["podSelector"]["matchLabels"],
        objs[("Deployment", "facedit")]["spec"]["selector"]["matchLabels"],
    ]
    for selector in selectors:
        assert selector.items() <= labels.items(), selector
    port = container(objs[("Deployment", "facedit")])["ports"][0]["name"]
    assert objs[("Service", "facedit")]["spec"]["ports"][0]["targetPort"] == port


def test_hpa_on_cpu_and_active_sessions():
    hpa = objects("base")[("HorizontalPodAutoscaler", "facedit")]
    assert hpa["spec"]["scaleTargetRef"]["name"] == "facedit"
    metrics = {m["type"]: m for m in hpa["spec"]["metrics"]}
    assert metrics["Resource"]["resource"]["name"] == "cpu"
    assert metrics["Pods"]["pods"]["metric"]["name"] == "facedit_active_sessions"


def test_indexed_job_shards_with_the_completion_index():
    job = objects("batch")[("Job", "facedit-clean")]
    spec, main = job["spec"], container(job)
    assert spec["completionMode"] == "Indexed"
    env = {e["name"]: e for e in main["env"]}
    shards = int(env["FACEDIT_SHARDS"]["value"])
    assert spec["completions"] == spec["parallelism"] == shards
    assert "job-completion-index" in env["JOB_COMPLETION_INDEX"]["valueFrom"]["fieldRef"]["fieldPath"]
    args = main["args"]
    assert main["command"] == ["/usr/local/bin/facedit"] and args[0] == "clean"
    assert args[args.index("--shard") + 1] == "$(JOB_COMPLETION_INDEX)/$(FACEDIT_SHARDS)"
    assert spec["template"]["spec"]["restartPolicy"] == "Never"
    # A pod told to stop finishes its takes in flight: one sent to the service is answered
    # within the service's request timeout, which the pod's grace must outlast.
    service_timeout = int(objects("base")[("ConfigMap", "facedit-config")]["data"]["FACEDIT_REQUEST_TIMEOUT_SECS"])
    assert spec["template"]["spec"]["terminationGracePeriodSeconds"] > service_timeout


def test_production_overlay():
    objs = objects("overlays/production")
    deploy = objs[("Deployment", "facedit")]
    assert all(o["metadata"].get("namespace") == "facedit" for k, o in objs.items() if k[0] != "Namespace")
    main = container(deploy)
    assert main["image"] == "registry.example.com/studio/facedit:0.1.0"
    env = {e["name"]: e.get("value") for e in main.get("env", [])}
    keys_file = env["FACEDIT_API_KEYS_FILE"]
    mounts = {m["name"]: m for m in main["volumeMounts"]}
    assert keys_file.startswith(mounts["api-keys"]["mountPath"] + "/") and mounts["api-keys"]["readOnly"]
    volumes = {v["name"]: v for v in deploy["spec"]["template"]["spec"]["volumes"]}
    assert volumes["api-keys"]["secret"]["secretName"] == "facedit-api-keys"
    assert "tmp" in mounts and "tmp" in volumes, "base mounts survive the merge"
    assert main["envFrom"][0]["configMapRef"]["name"] == "facedit-config"
    assert objs[("HorizontalPodAutoscaler", "facedit")]["spec"]["minReplicas"] == 3
    assert objs[("ConfigMap", "facedit-config")]["data"]["FACEDIT_BIND"] == "0.0.0.0:8080", "merged, not replaced"


def memory_bytes(quantity: str) -> int:
    units = {"Ki": 2**10, "Mi": 2**20, "Gi": 2**30}
    return int(quantity[:-2]) * units[quantity[-2:]] if quantity[-2:] in units else int(quantity)


@pytest.mark.parametrize("kust", ["base", "overlays/production"])
def test_sessions_fit_the_memory_limit(kust):
    # At worst a session frame holds ~2.9 KiB (edited end to end, opened from CSV: the figures of
    # `facedit-service --help`); sessions may take at most two thirds of the limit, the rest is
    # the networks' and the REST requests'. The service's default budget would not fit.
    objs = objects(kust)
    limit = memory_bytes(container(objs[("Deployment", "facedit")])["resources"]["limits"]["memory"])
    budget = int(objs[("ConfigMap", "facedit-config")]["data"]["FACEDIT_SESSION_FRAMES_BUDGET"])
    assert budget * 2.9 * 1024 <= limit * 2 / 3, (budget, limit)


def test_renderer_rejects_what_it_does_not_implement(tmp_path):
    (tmp_path / "kustomization.yaml").write_text("resources: []\ncommonLabels: {a: b}\n")
    with pytest.raises(ValueError, match="commonLabels"):
        kustomize_lite.render(tmp_path)


def test_validation_is_strict():
    bad = kustomize_lite.load_docs(K8S / "base" / "deployment.yaml")[0]
    bad["spec"]["template"]["spec"]["containers"][0]["livenessProbe"]["httpGet"]["pathh"] = "/x"
    with pytest.raises(kubernetes_validate.ValidationError):
        kubernetes_validate.validate(bad, VERSIONS[-1], strict=True)


def declared_env(path) -> set[str]:
    """The `env = "FACEDIT_*"` names a clap config declares."""
    import re
    return set(re.findall(r'env = "(FACEDIT_\w+)"', path.read_text()))


def test_every_variable_set_is_one_the_binaries_read():
    service = declared_env(ROOT / "service" / "src" / "config.rs")
    cli = declared_env(ROOT / "service" / "src" / "bin" / "facedit" / "cli.rs")
    objs = objects("overlays/production")
    used = set(objs[("ConfigMap", "facedit-config")]["data"]) | {
        e["name"] for e in container(objs[("Deployment", "facedit")]).get("env", [])}
    unknown = {v for v in used if v.startswith("FACEDIT_")} - service
    assert not unknown, f"the service has no option for {sorted(unknown)}"
    job_env = {e["name"] for e in container(objects("batch")[("Job", "facedit-clean")])["env"]}
    # FACEDIT_SHARDS only feeds the --shard argument; FACEDIT_LOG_JSON is read by the CLI's logger.
    unknown = {v for v in job_env if v.startswith("FACEDIT_")} - cli - {"FACEDIT_SHARDS", "FACEDIT_LOG_JSON"}
    assert not unknown, f"the CLI has no option for {sorted(unknown)}"
