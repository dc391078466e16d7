"""A tiny offline kustomize for the features k8s/ uses, so the tests need no kustomize binary.

Supported: ``resources`` (files, and directories holding a kustomization.yaml), ``namespace``,
``images`` (newName / newTag / digest) and ``patches`` given by ``path`` as strategic-merge
patches. Strategic merge follows the Kubernetes patch strategy for the lists k8s/ patches:
lists of containers, env, volumes, ports, volumeMounts and topology spread constraints merge by
their key; every other list is replaced; maps merge recursively. Anything else in a
kustomization is rejected, so the renderer never silently differs from kustomize.
"""

from __future__ import annotations

import copy
from pathlib import Path

import yaml

SUPPORTED = {"apiVersion", "kind", "resources", "namespace", "images", "patches"}

# Kubernetes' patchMergeKey for the list fields that have one (by field name).
MERGE_KEYS = {
    "containers": "name",
    "initContainers": "name",
    "env": "name",
    "envFrom": None,  # atomic: replaced
    "volumes": "name",
    "volumeMounts": "mountPath",
    "ports": "containerPort",
    "imagePullSecrets": "name",
    "topologySpreadConstraints": "topologyKey",
}

CLUSTER_SCOPED = {"Namespace", "ClusterRole", "ClusterRoleBinding", "PersistentVolume",
                  "StorageClass", "CustomResourceDefinition", "PriorityClass"}


def load_docs(path: Path) -> list[dict]:
    """Every non-empty YAML document of a file."""
    with path.open() as f:
        return [d for d in yaml.safe_load_all(f) if d]


def render(directory: Path) -> list[dict]:
    """The resources a kustomization directory builds, transformed like kustomize would."""
    kust = load_docs(directory / "kustomization.yaml")[0]
    unknown = set(kust) - SUPPORTED
    if unknown:
        raise ValueError(f"{directory}: kustomize_lite does not support {sorted(unknown)}")
    resources = []
    for entry in kust.get("resources", []):
        target = (directory / entry).resolve()
        resources.extend(render(target) if target.is_dir() else load_docs(target))
    for patch in kust.get("patches", []):
        if set(patch) != {"path"}:
            raise ValueError(f"{directory}: only `patches: - path:` is supported, got {patch}")
        for doc in load_docs(directory / patch["path"]):
            apply_patch(resources, doc)
    for image in kust.get("images", []):
        set_image(resources, image)
    if "namespace" in kust:
        for res in resources:
            if res["kind"] not in CLUSTER_SCOPED:
                res["metadata"]["namespace"] = kust["namespace"]
    return resources


def apply_patch(resources: list[dict], patch: dict) -> None:
    """Strategic-merges `patch` into the one resource of the same kind and name."""
    name = patch["metadata"]["name"]
    matches = [r for r in resources if r["kind"] == patch["kind"] and r["metadata"]["name"] == name]
    if len(matches) != 1:
        raise ValueError(f"patch {patch['kind']}/{name} matches {len(matches)} resources")
    merged = merge(matches[0], patch)
    matches[0].clear()
    matches[0].update(merged)


def merge(base, patch, field: str | None = None):
    """Strategic merge of two YAML values; `field` is the key under which they sit."""
    if isinstance(base, dict) and isinstance(patch, dict):
        out = copy.deepcopy(base)
        for key, value in patch.items():
            out[key] = merge(base[key], value, key) if key in base else copy.deepcopy(value)
        return out
    if isinstance(base, list) and isinstance(patch, list) and MERGE_KEYS.get(field):
        return merge_list(base, patch, MERGE_KEYS[field], field)
    return copy.deepcopy(patch)


def merge_list(base: list, patch: list, key: str, field: str) -> list:
    """Items with the same key merge; new items are added (kustomize puts them first)."""
    out = [copy.deepcopy(item) for item in base]
    added = []
    for item in patch:
        index = next((i for i, b in enumerate(out) if b.get(key) == item.get(key)), None)
        if index is None:
            added.append(copy.deepcopy(item))
        else:
            out[index] = merge(out[index], item, field)
    return added + out


def set_image(resources: list[dict], image: dict) -> None:
    """kustomize's image transformer on every container of every pod template."""
    for container in containers(resources):
        name, _, tag = container["image"].partition(":")
        if name != image["name"]:
            continue
        new_name = image.get("newName", name)
        if "digest" in image:
            container["image"] = f"{new_name}@{image['digest']}"
        else:
            container["image"] = f"{new_name}:{image.get('newTag', tag)}" if (tag or "newTag" in image) else new_name


def containers(resources: list[dict]):
    """Every container and init container of Deployments, Jobs, StatefulSets, DaemonSets."""
    for res in resources:
        spec = res.get("spec", {}).get("template", {}).get("spec", {})
        yield from spec.get("containers", [])
        yield from spec.get("initContainers", [])


def normalise(value, field: str | None = None):
    """Orders merge-keyed lists by key, so two renders compare regardless of item order."""
    if isinstance(value, dict):
        return {k: normalise(v, k) for k, v in value.items()}
    if isinstance(value, list):
        items = [normalise(v, field) for v in value]
        key = MERGE_KEYS.get(field)
        return sorted(items, key=lambda i: str(i.get(key))) if key else items
    return value


def by_identity(resources: list[dict]) -> dict:
    """Resources keyed by (kind, namespace, name), normalised."""
    return {(r["kind"], r["metadata"].get("namespace"), r["metadata"]["name"]): normalise(r) for r in resources}
