"""The committed OpenAPI document (proto/openapi.json, generated from the wire types) is valid
OpenAPI 3.1, and it says what access control the service applies."""

import json
from pathlib import Path

import pytest
from openapi_spec_validator import validate
from openapi_spec_validator.validation.exceptions import OpenAPIValidationError

DOC = Path(__file__).resolve().parents[2] / "proto" / "openapi.json"


def load() -> dict:
    return json.loads(DOC.read_text())


def test_the_document_is_valid_openapi_3_1():
    doc = load()
    assert doc["openapi"].startswith("3.1")
    validate(doc)


def test_the_validator_is_strict():
    doc = load()
    doc["paths"]["/v1/edit"]["post"]["responses"]["200"]["content"] = "not an object"
    with pytest.raises(OpenAPIValidationError):
        validate(doc)


def test_every_v1_route_declares_its_key_and_refusals():
    doc = load()
    schemes = doc["components"]["securitySchemes"]
    for path, item in doc["paths"].items():
        for method, op in item.items():
            if not path.startswith("/v1/"):
                assert "security" not in op, f"{method} {path} is open for probes"
                continue
            assert {} in op["security"], f"{method} {path}: access control is off by default"
            assert {"bearer": []} in op["security"], f"{method} {path}"
            assert {"401", "403", "429"} <= set(op["responses"]), f"{method} {path}"
            for requirement in op["security"]:
                assert set(requirement) <= set(schemes)
