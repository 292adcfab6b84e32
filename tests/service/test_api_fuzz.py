"""Fuzz the API from its own OpenAPI spec against a real server: no 500s, spec-conformant."""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from service_support import Server

from service.app import create_app
from service.settings import Settings

schema = schemathesis.openapi.from_dict(create_app(Settings()).openapi())

pytestmark = pytest.mark.slow


@schema.parametrize()
@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.filter_too_much,
        HealthCheck.data_too_large,
    ],
)
def test_api_conforms_to_its_spec(case: schemathesis.Case, server: Server) -> None:
    # Semantic checks beyond the schema (a corrupt PGM, parameters that make the model
    # diverge) rightly answer 422 to schema-valid bodies, so that one check is left out.
    case.call_and_validate(
        base_url=server.url, excluded_checks=[schemathesis.checks.positive_data_acceptance]
    )
