"""Error envelope, auth on writes, body and batch limits."""

from __future__ import annotations

import json

import pytest

from tests.app.factories import assert_envelope, create_valve, sample, valve

KEY = "s3cret-key"


@pytest.fixture
def secured(make_client):
    return make_client(api_keys=f"{KEY},other-key")


def _auth(key=KEY):
    return {"authorization": f"Bearer {key}"}


def test_writes_need_a_valid_key(secured):
    writes = [
        ("post", "/valves", valve("BV-1")),
        ("patch", "/valves/BV-1", {"flight_cycles": 10}),
        ("post", "/valves/BV-1/oil-samples", sample("A", 10, 6)),
        (
            "post",
            "/oil-samples/batch",
            {"samples": [sample("A", 10, 6, valve_id="BV-1")]},
        ),
        ("post", "/valve-types", {"type_id": "t", "base_type": "nfpsv-paper"}),
    ]
    for method, path, body in writes:
        for headers in (
            {},
            _auth("wrong"),
            {"authorization": KEY},
            {"authorization": "Bearer "},
        ):
            r = getattr(secured, method)(path, json=body, headers=headers)
            assert_envelope(r, 401, "Unauthorized")
            assert r.headers["www-authenticate"] == "Bearer"
    assert secured.get("/valves").json()["count"] == 0
    assert len(secured.get("/valve-types").json()["data"]) == 2
    r = secured.post("/valves", json=valve("BV-1"), headers=_auth())
    assert r.status_code == 201
    r = secured.post("/valves", json=valve("BV-2"), headers=_auth("other-key"))
    assert r.status_code == 201
    assert secured.get("/valves/BV-1").status_code == 200
    assert secured.get("/health").json()["auth"] == "bearer"


def test_open_service_says_so(client):
    assert client.get("/health").json()["auth"] == "open"


def test_unknown_path_and_method(client):
    assert_envelope(client.get("/nope"), 404, "NotFound")
    assert_envelope(client.delete("/valves"), 405, "MethodNotAllowed")


def test_malformed_json_is_422(client):
    r = client.post(
        "/valves", content=b"{not json", headers={"content-type": "application/json"}
    )
    assert_envelope(r, 422)
    r = client.post(
        "/oil-samples/batch",
        content=b"[1,",
        headers={"content-type": "application/json"},
    )
    assert_envelope(r, 422)
    r = client.post("/oil-samples/batch", json={"samples": []})
    assert_envelope(r, 422)


def test_non_finite_and_huge_numbers(client):
    r = client.post(
        "/valves",
        content=b'{"valve_id": "x", "initial_clearance_um": NaN}',
        headers={"content-type": "application/json"},
    )
    assert_envelope(r, 422)
    r = client.post("/valves", json=valve("x", flight_cycles_at_install=10**30))
    assert_envelope(r, 422)
    r = client.post("/valves", json=valve("x", initial_clearance_um=1e308))
    assert_envelope(r, 422)
    create_valve(client, "BV-1")
    s = sample("A", 10, 6, contamination_standard="NAS1638")
    del s["contamination_class"]
    s["particle_counts_per_100ml"] = {"5-15": 1e300}
    assert_envelope(client.post("/valves/BV-1/oil-samples", json=s), 422)


def test_body_limit_with_and_without_content_length(make_client):
    c = make_client(max_body_bytes=2000)
    create_valve(c, "BV-1")
    samples = [sample(f"S-{i}", i, 6, valve_id="BV-1") for i in range(40)]
    body = json.dumps({"samples": samples}).encode()
    assert len(body) > 2001
    r = c.post(
        "/oil-samples/batch", content=body, headers={"content-type": "application/json"}
    )
    assert_envelope(r, 413, "PayloadTooLarge")

    def chunks():
        for i in range(0, len(body), 500):
            yield body[i : i + 500]

    r = c.post(
        "/oil-samples/batch",
        content=chunks(),
        headers={"content-type": "application/json"},
    )
    assert "content-length" not in r.request.headers
    assert_envelope(r, 413, "PayloadTooLarge")
    exact = json.dumps({"samples": samples[:5]}).encode()
    exact += b" " * (2000 - len(exact))
    r = c.post(
        "/oil-samples/batch",
        content=exact,
        headers={"content-type": "application/json"},
    )
    assert r.status_code == 201, r.text
    over = exact + b" "
    r = c.post(
        "/oil-samples/batch", content=over, headers={"content-type": "application/json"}
    )
    assert_envelope(r, 413)
    assert c.get("/valves/BV-1/oil-samples").json()["count"] == 5


def test_batch_sample_limit(make_client):
    c = make_client(max_batch_samples=3)
    create_valve(c, "BV-1")
    samples = [sample(f"S-{i}", i, 6, valve_id="BV-1") for i in range(4)]
    assert_envelope(c.post("/oil-samples/batch", json={"samples": samples}), 413)
    assert (
        c.post("/oil-samples/batch", json={"samples": samples[:3]}).status_code == 201
    )


def test_internal_error_shows_no_traceback(make_client, monkeypatch):
    from app.prognosis import valves

    def boom(*_args, **_kwargs):
        raise RuntimeError("secret /srv/app/file.py detail")

    monkeypatch.setattr(valves, "get_json", boom)
    c = make_client(raise_server_exceptions=False)
    r = c.get("/valves/BV-1")
    body = assert_envelope(r, 500, "InternalServerError")
    text = r.text
    assert "Traceback" not in text
    assert "secret" not in text
    assert ".py" not in text
    assert body["fields"] == []
