"""Abuse: writes without a valid key, oversized bodies, unknown fields, injection
strings, non-finite and huge numbers, and a forced internal error.

Every write route comes from the OpenAPI document (a POST, PATCH, PUT or DELETE
that is not one of the pure computations api.md calls reads), so a new write
route fails this file until it is covered here.
"""

from __future__ import annotations

import http.client
import json
from collections.abc import Callable
from typing import Any
from urllib.parse import quote

import pytest

from app.core.identifiers import normalise_identifier
from tests.app.factories import assert_envelope
from tests.reliability.conftest import API_KEY, AUTH

PURE = {
    ("POST", "/simulations/step-response"),
    ("POST", "/simulations/pressure-current"),
    ("POST", "/service-life"),
    ("POST", "/erosion-rate"),
}
WRITE_METHODS = {"post", "patch", "put", "delete"}
TS = "2025-03-01T10:00:00Z"


def _sample(sample_id: str, cycles: int, **fields: Any) -> dict[str, Any]:
    body = {
        "sample_id": sample_id,
        "sampled_at": TS,
        "flight_cycles": cycles,
        "contamination_standard": "GJB420B",
        "contamination_class": "6",
    }
    return {**body, **fields}


# One valid request per write route: with the key it succeeds, so a 401 without
# it is the key's doing alone. (path, JSON body or CSV text, content type)
def _measurement(mid: str, **extra: Any) -> dict[str, Any]:
    return {
        "measurement_id": mid,
        "kind": "clearance_um",
        "value": 50.5,
        "flight_cycles": 0,
        "measured_at": TS,
        "source": "inspection",
        **extra,
    }


WRITES: dict[tuple[str, str], tuple[str, Any, str]] = {
    ("POST", "/valves"): ("/valves", {"valve_id": "NEW-1"}, "json"),
    ("PATCH", "/valves/{valve_id}"): (
        "/valves/AUTH-1",
        {"flight_cycles": 7000},
        "json",
    ),
    ("POST", "/valves/{valve_id}/oil-samples"): (
        "/valves/AUTH-1/oil-samples",
        _sample("AUTH-S1", 100),
        "json",
    ),
    ("POST", "/oil-samples/batch"): (
        "/oil-samples/batch",
        {"samples": [_sample("AUTH-S2", 200, valve_id="AUTH-1")]},
        "json",
    ),
    ("POST", "/valve-types"): (
        "/valve-types",
        {"type_id": "auth-type", "parameter_overrides_si": {}},
        "json",
    ),
    # Fleet records: AUTH-AC, AUTH-2, AUTH-SV0, AUTH-FE0 exist beforehand.
    ("PATCH", "/aircraft/{registration}"): (
        "/aircraft/AUTH-AC",
        {"flight_cycles": 10},
        "json",
    ),
    ("POST", "/aircraft"): ("/aircraft", {"registration": "AUTH-AC2"}, "json"),
    ("PUT", "/aircraft/{registration}/duty"): (
        "/aircraft/AUTH-AC/duty",
        {"segments": [{"name": "parking brake", "current_ma": 60, "time_s": 240}]},
        "json",
    ),
    ("DELETE", "/aircraft/{registration}/duty"): (
        "/aircraft/AUTH-AC/duty",
        None,
        "json",
    ),
    ("POST", "/aircraft-counters"): (
        "/aircraft-counters",
        {"readings": [{"registration": "AUTH-AC", "flight_cycles": 20}]},
        "json",
    ),
    ("POST", "/aircraft/{registration}/fluid-events"): (
        "/aircraft/AUTH-AC/fluid-events",
        {
            "event_id": "AUTH-FE1",
            "kind": "flush",
            "aircraft_flight_cycles": 20,
            "performed_at": TS,
        },
        "json",
    ),
    ("POST", "/aircraft/{registration}/oil-samples"): (
        "/aircraft/AUTH-AC/oil-samples",
        {**_sample("AUTH-AS1", 0), "aircraft_flight_cycles": 20}
        | {"flight_cycles": None},
        "json",
    ),
    ("POST", "/counter-readings/{reading_id}/void"): (
        "/counter-readings/1/void",  # AUTH-AC's registration reading
        {"reason": "registered with the wrong count"},
        "json",
    ),
    ("POST", "/fluid-events/{event_id}/void"): (
        "/fluid-events/AUTH-FE0/void",
        {"reason": "entered twice"},
        "json",
    ),
    ("POST", "/installations/{installation_id}/void"): (
        "/installations/2/void",  # AUTH-2's installation on AUTH-AC
        {"reason": "wrong aircraft"},
        "json",
    ),
    ("POST", "/oil-samples/{sample_id}/void"): (
        "/oil-samples/AUTH-S2/void",
        {"reason": "lab mix-up"},
        "json",
    ),
    ("POST", "/shop-visits/{visit_id}/void"): (
        "/shop-visits/AUTH-SV0/void",
        {"reason": "wrong valve"},
        "json",
    ),
    ("POST", "/valves/{valve_id}/installations"): (
        "/valves/AUTH-1/installations",
        {
            "aircraft_registration": "AUTH-AC",
            "aircraft_flight_cycles": 20,
            "installed_at": TS,
        },
        "json",
    ),
    ("POST", "/valves/{valve_id}/removals"): (
        "/valves/AUTH-1/removals",
        {"aircraft_flight_cycles": 20, "removed_at": TS},
        "json",
    ),
    ("POST", "/valves/{valve_id}/shop-visits"): (
        "/valves/AUTH-1/shop-visits",
        {"visit_id": "AUTH-SV1", "performed_at": TS, "work": "inspection"},
        "json",
    ),
    # Measurements; the batch (sent first) stores AUTH-M1, then voided.
    ("POST", "/measurements/batch"): (
        "/measurements/batch",
        {"measurements": [_measurement("AUTH-M1", valve_id="AUTH-1")]},
        "json",
    ),
    ("POST", "/measurements/{measurement_id}/void"): (
        "/measurements/AUTH-M1/void",
        {"reason": "wrong valve"},
        "json",
    ),
    ("POST", "/valves/{valve_id}/measurements"): (
        "/valves/AUTH-1/measurements",
        _measurement("AUTH-M2"),
        "json",
    ),
    ("PATCH", "/valve-types/{type_id}/erosion-factor"): (
        "/valve-types/nfpsv-paper/erosion-factor",
        {"enabled": True},
        "json",
    ),
}
CSV_WRITE = (
    "valve_id,sample_id,sampled_at,flight_cycles,contamination_standard,"
    f"contamination_class\nAUTH-1,AUTH-S3,{TS},300,GJB420B,6\n"
)
BAD_AUTH = [
    {},
    {"Authorization": "Bearer wrong-key"},
    {"Authorization": f"Bearer {API_KEY}x"},
    {"Authorization": f"Bearer {API_KEY[:-1]}"},
    {"Authorization": f"Basic {API_KEY}"},
    {"Authorization": API_KEY},
    {"Authorization": "Bearer "},
    {"Authorization": "Bearer"},
    {"X-API-Key": API_KEY},
]


def _send(client: Any, method: str, path: str, body: Any, kind: str, headers: Any):
    if kind == "csv":
        headers = {**headers, "Content-Type": "text/csv"}
        return client.request(method, path, content=body, headers=headers)
    return client.request(method, path, json=body, headers=headers)


def _snapshot(client: Any) -> Any:
    valves = client.get("/valves", params={"limit": 1000}).json()
    samples = client.get("/valves/AUTH-1/oil-samples").json()
    types = client.get("/valve-types").json()
    return valves, samples, types


def _write_routes(client: Any) -> set[tuple[str, str]]:
    paths = client.get("/openapi.json").json()["paths"]
    return {
        (m.upper(), p)
        for p, ops in paths.items()
        for m in ops
        if m in WRITE_METHODS and (m.upper(), p) not in PURE
    }


def test_every_write_needs_a_valid_key(make_client: Callable[..., Any]) -> None:
    client = make_client(api_keys=(API_KEY,))
    assert _write_routes(client) == set(WRITES), "cover every write route here"
    # The document says so: the bearer scheme on every write, on nothing else.
    spec = client.get("/openapi.json").json()
    assert spec["components"]["securitySchemes"]["bearer"]["scheme"] == "bearer"
    for path, ops in spec["paths"].items():
        for method, op in ops.items():
            secured = op.get("security") == [{"bearer": []}]
            assert secured == ((method.upper(), path) in WRITES), (method, path)
    r = client.post("/valves", json={"valve_id": "AUTH-1"}, headers=AUTH)
    assert r.status_code == 201, r.text
    for path, body in [
        ("/aircraft", {"registration": "AUTH-AC"}),
        ("/valves", {"valve_id": "AUTH-2", "aircraft_registration": "AUTH-AC"}),
        (
            "/valves/AUTH-1/shop-visits",
            {"visit_id": "AUTH-SV0", "performed_at": TS, "work": "inspection"},
        ),
        (
            "/aircraft/AUTH-AC/fluid-events",
            {
                "event_id": "AUTH-FE0",
                "kind": "filter_change",
                "aircraft_flight_cycles": 0,
                "performed_at": TS,
            },
        ),
    ]:
        r = client.post(path, json=body, headers=AUTH)
        assert r.status_code == 201, r.text
    before = _snapshot(client)
    requests = [(m, *WRITES[(m, p)]) for m, p in sorted(WRITES)]
    requests.append(("POST", "/oil-samples/batch", CSV_WRITE, "csv"))
    # An invalid body without a key is still a 401: nothing about the body leaks.
    requests.append(("POST", "/valves", {"valve_id": 5, "nope": 1}, "json"))
    for method, path, body, kind in requests:
        for headers in BAD_AUTH:
            r = _send(client, method, path, body, kind, headers)
            env = assert_envelope(r, 401, "Unauthorized")
            assert r.headers.get("www-authenticate") == "Bearer", (path, headers)
            assert API_KEY not in r.text
            assert env["detail"]
        r = _send(client, method, f"{path}?api_key={API_KEY}", body, kind, {})
        assert_envelope(r, 401, "Unauthorized")
    assert _snapshot(client) == before, "a refused write changed something"
    # The same requests with the key succeed: the key alone made the 401s.
    for method, path, body, kind in requests[:-1]:
        r = _send(client, method, path, body, kind, AUTH)
        # (POST /valve-types answers 202: its tables are computed in the background)
        assert r.status_code in (200, 201, 202), (method, path, r.text)


LIMIT = 4096


def _batch_of_size(size: int, valve_id: str = "BIG-1") -> bytes:
    """A valid batch JSON of exactly ``size`` bytes (padded with spaces)."""
    body = json.dumps({"samples": [_sample("BIG-S1", 10, valve_id=valve_id)]})
    raw = body.encode()
    assert len(raw) <= size
    return raw[:-1] + b" " * (size - len(raw)) + b"}"


@pytest.mark.parametrize("backend", ["sqlite"])
def test_body_one_byte_over_the_limit_in_process(make_client: Any) -> None:
    client = make_client(api_keys=(API_KEY,), max_body_bytes=LIMIT)
    assert client.post("/valves", json={"valve_id": "BIG-1"}, headers=AUTH).is_success
    headers = {**AUTH, "Content-Type": "application/json"}
    over = client.post(
        "/oil-samples/batch", content=_batch_of_size(LIMIT + 1), headers=headers
    )
    assert_envelope(over, 413, "PayloadTooLarge")
    assert client.get("/valves/BIG-1/oil-samples").json()["count"] == 0

    # Streamed without Content-Length (the ASGI body arrives in chunks).
    def chunks():
        data = _batch_of_size(LIMIT + 1)
        for i in range(0, len(data), 1000):
            yield data[i : i + 1000]

    r = client.post("/oil-samples/batch", content=chunks(), headers=headers)
    assert_envelope(r, 413, "PayloadTooLarge")
    assert client.get("/valves/BIG-1/oil-samples").json()["count"] == 0
    # A 413 on every route that takes a body, reads included.
    paths = client.get("/openapi.json").json()["paths"]
    for path, ops in paths.items():
        for method in ops:
            if method in WRITE_METHODS:
                url = path.replace("{valve_id}", "BIG-1")
                r = client.request(
                    method, url, content=b"{" + b" " * LIMIT + b"}", headers=headers
                )
                assert_envelope(r, 413, "PayloadTooLarge")
    at = client.post(
        "/oil-samples/batch", content=_batch_of_size(LIMIT), headers=headers
    )
    assert at.status_code == 201, at.text
    assert client.get("/valves/BIG-1/oil-samples").json()["count"] == 1


def _raw_post(port: int, path: str, body: bytes, *, chunked: bool) -> tuple[int, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    try:
        conn.putrequest("POST", path)
        conn.putheader("Authorization", f"Bearer {API_KEY}")
        conn.putheader("Content-Type", "application/json")
        if chunked:
            conn.putheader("Transfer-Encoding", "chunked")
        else:
            conn.putheader("Content-Length", str(len(body)))
        conn.endheaders()
        try:
            if chunked:
                for i in range(0, len(body), 700):
                    part = body[i : i + 700]
                    conn.send(f"{len(part):x}\r\n".encode() + part + b"\r\n")
                conn.send(b"0\r\n\r\n")
            else:
                conn.send(body)
        except (TimeoutError, BrokenPipeError, ConnectionResetError):
            pass  # the server may answer 413 and close before reading it all
        resp = conn.getresponse()
        return resp.status, resp.read()
    finally:
        conn.close()


@pytest.mark.slow
def test_body_one_byte_over_the_limit_over_http(
    fresh_db: Any, live_server: Any
) -> None:
    """Through uvicorn: with Content-Length and chunked, 4096 + 1 bytes -> 413."""
    server = live_server(
        fresh_db("sqlite"), env={"VALVE_LIFE_MAX_BODY_BYTES": str(LIMIT)}
    )
    import httpx

    assert httpx.post(
        server.url + "/valves", json={"valve_id": "BIG-1"}, headers=AUTH
    ).is_success
    for chunked in (False, True):
        status, body = _raw_post(
            server.port,
            "/oil-samples/batch",
            _batch_of_size(LIMIT + 1),
            chunked=chunked,
        )
        assert status == 413, (chunked, body)
        assert json.loads(body)["error"] == "PayloadTooLarge"
        listed = httpx.get(server.url + "/valves/BIG-1/oil-samples").json()
        assert listed["count"] == 0
    # A much larger chunked body is cut off early, not read to the end.
    status, _ = _raw_post(
        server.port,
        "/oil-samples/batch",
        b"[" + b" " * (4 * 1024 * 1024) + b"]",
        chunked=True,
    )
    assert status == 413
    for chunked in (False, True):
        status, body = _raw_post(
            server.port, "/oil-samples/batch", _batch_of_size(LIMIT), chunked=chunked
        )
        assert status in (200, 201), (chunked, body)
    assert httpx.get(server.url + "/valves/BIG-1/oil-samples").json()["count"] == 1
    assert "Traceback" not in server.log_text()


UNKNOWN_FIELDS = [
    ("POST", "/valves", {"valve_id": "U-1", "colour": "red"}, ["colour"]),
    ("PATCH", "/valves/U-0", {"flight_cycles": 10, "owner": "x"}, ["owner"]),
    (
        "POST",
        "/valves/U-0/oil-samples",
        {**_sample("U-S1", 10), "lab": "x"},
        ["lab"],
    ),
    (
        "POST",
        "/oil-samples/batch",
        {"samples": [{**_sample("U-S2", 10, valve_id="U-0"), "lab": "x"}]},
        [0, "lab"],
    ),
    ("POST", "/oil-samples/batch", {"samples": [], "lab": "x"}, ["lab"]),
    ("POST", "/valve-types", {"type_id": "u", "base": "nfpsv-paper"}, ["base"]),
    ("POST", "/simulations/step-response", {"clearance": 50}, ["clearance"]),
    ("POST", "/simulations/pressure-current", {"max_current": 60}, ["max_current"]),
    ("POST", "/service-life", {"start": 6}, ["start"]),
    ("POST", "/erosion-rate", {"distance_um": 50, "lvl": 6}, ["lvl"]),
]


@pytest.mark.parametrize("backend", ["sqlite"])
def test_unknown_fields_are_422(make_client: Any) -> None:
    client = make_client(api_keys=(API_KEY,))
    assert client.post("/valves", json={"valve_id": "U-0"}, headers=AUTH).is_success
    before = _snapshot_of(client, "U-0")
    for method, path, body, loc in UNKNOWN_FIELDS:
        r = client.request(method, path, json=body, headers=AUTH)
        env = assert_envelope(r, 422, "UnprocessableInput")
        assert any(f["loc"] == loc for f in env["fields"]), (path, env)
    # A lab file's extra columns are kept as lab metadata, and named in
    # the answer; a mistyped required column leaves it missing: a 422.
    csv_text = (
        "valve_id,sample_id,sampled_at,flight_cycle,contamination_standard,"
        f"contamination_class,lab\nU-0,U-S3,{TS},10,GJB420B,6,x\n"
    )
    r = client.post(
        "/oil-samples/batch",
        content=csv_text,
        headers={**AUTH, "Content-Type": "text/csv"},
    )
    env = assert_envelope(r, 422, "UnprocessableInput")
    assert "missing columns ['flight_cycles']" in env["detail"]
    assert "'flight_cycle'" in env["detail"]  # listed among the metadata columns
    assert _snapshot_of(client, "U-0") == before


def _snapshot_of(client: Any, valve_id: str) -> Any:
    return (
        client.get("/valves", params={"limit": 1000}).json(),
        client.get(f"/valves/{valve_id}/oil-samples").json(),
        client.get("/valve-types").json(),
    )


INJECTIONS = [
    "'; DROP TABLE valves; --",
    "Robert'); DELETE FROM oil_samples WHERE ('1'='1",
    '" OR "1"="1',
    "1 OR 1=1",
    "<script>alert('x')</script>",
    '<img src=x onerror="alert(1)">',
    "..\\..\\windows\\win.ini",
    "....",
    "%2e%2e%2f%2e%2e%2fetc%2fpasswd",
    "%00",
    "${jndi:ldap://127.0.0.1/x}",
    "{{7*7}}",
    "Ωμέγα-𝔘𝔫𝔦𝔠𝔬𝔡𝔢-😀",
    "\u202egnp.exe",
    "e\u0301\u0301",
    " leading and trailing ",
    "x" * 128,
]
CSV_CELLS = [  # as sample ids: anything but '/' and control characters
    '=HYPERLINK("evil","x")',
    "=1+2",
    "+SUM(A1:A9)",
    "@cmd",
    "-2+3",
    'quote " and comma , inside',
    "<b>bold",
    "'; DROP TABLE oil_samples; --",
    "inner  spaces  kept",
]


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_injection_strings_are_stored_and_returned_literally(
    backend: str, fresh_db: Any, live_server: Any
) -> None:
    """Over real HTTP: Starlette's TestClient decodes a path twice, which would
    hide (or fake) a double-decoding bug behind a '%2e%2e%2f' id."""
    import httpx

    server = live_server(fresh_db(backend))
    with httpx.Client(base_url=server.url, timeout=30) as client:
        _injections(client)
    assert "Traceback" not in server.log_text()


def _injections(client: Any) -> None:
    ids = []
    for i, text in enumerate(INJECTIONS):
        # Ids may hold anything but '/', control, zero-width and direction
        # characters and leading or trailing space; they are stored in NFKC.
        sent = text.replace("/", "\\")
        if sent != text:
            r = client.post("/valves", json={"valve_id": text}, headers=AUTH)
            assert_envelope(r, 422, "UnprocessableInput")
        try:
            valve_id = normalise_identifier(sent)
        except ValueError:
            r = client.post("/valves", json={"valve_id": sent}, headers=AUTH)
            assert_envelope(r, 422, "UnprocessableInput")
            continue
        ids.append(valve_id)
        registration = valve_id
        body = {"valve_id": sent, "aircraft_registration": sent, "position": text}
        r = client.post("/valves", json=body, headers=AUTH)
        assert r.status_code == 201, (text, r.text)
        assert r.json()["valve_id"] == valve_id
        path = f"/valves/{quote(valve_id, safe='')}"
        got = client.get(path)
        assert got.status_code == 200, (text, got.text)
        assert got.headers["content-type"].startswith("application/json")
        assert got.json()["valve_id"] == valve_id
        assert got.json()["position"] == text
        listed = client.get(
            "/valves", params={"aircraft_registration": registration}
        ).json()
        assert [v["valve_id"] for v in listed["data"]] == [valve_id], text
        sid = f"{valve_id}#{i}"[-128:]
        r = client.post(f"{path}/oil-samples", json=_sample(sid, 100 + i), headers=AUTH)
        assert r.status_code == 201, (text, r.text)
        samples = client.get(f"{path}/oil-samples").json()
        assert [s["sample_id"] for s in samples["data"]] == [sid]
    all_valves = client.get("/valves", params={"limit": 1000}).json()
    assert sorted(v["valve_id"] for v in all_valves["data"]) == sorted(ids)

    # CSV cells: stored as text, no formula evaluation, no trimming.
    client.post("/valves", json={"valve_id": "CSV-1"}, headers=AUTH)
    lines = [
        "valve_id,sample_id,sampled_at,flight_cycles,contamination_standard,"
        "contamination_class"
    ]
    for i, cell in enumerate(CSV_CELLS):
        quoted = '"' + cell.replace('"', '""') + '"'
        lines.append(
            f"CSV-1,{quoted},2025-03-0{i + 1}T10:00:00Z,{10 * (i + 1)},GJB420B,6"
        )
    r = client.post(
        "/oil-samples/batch",
        content="\n".join(lines) + "\n",
        headers={**AUTH, "Content-Type": "text/csv"},
    )
    assert r.status_code == 201, r.text
    answer = r.json()
    assert (answer["created"], answer["unchanged"]) == (len(CSV_CELLS), 0)
    assert answer["metadata_columns"] == []
    listed = client.get("/valves/CSV-1/oil-samples").json()["data"]
    assert [s["sample_id"] for s in listed] == CSV_CELLS

    # Path traversal through the path: refused or unknown, never a 500.
    for path in [
        "/valves/..%2F..%2Fetc%2Fpasswd",
        "/valves/%2e%2e",
        "/valves/%00",
        "/valves/a%2Fb/oil-samples",
        "/valves/%ff%fe",
    ]:
        r = client.get(path)
        assert r.status_code in (404, 422), (path, r.status_code, r.text)
        assert_envelope(r, r.status_code)
    # And the tables are intact.
    assert len(client.get("/valves", params={"limit": 1000}).json()["data"]) == (
        len(ids) + 1
    )


NON_FINITE = ["NaN", "Infinity", "-Infinity", "1e309", "-1e309", "1" + "0" * 400]


@pytest.mark.parametrize("backend", ["sqlite"])
def test_non_finite_and_huge_numbers_are_4xx(make_client: Any) -> None:
    client = make_client(api_keys=(API_KEY,), raise_server_exceptions=False)
    assert client.post("/valves", json={"valve_id": "N-1"}, headers=AUTH).is_success
    headers = {**AUTH, "Content-Type": "application/json"}
    templates = [
        ("/valves", '{"valve_id": "N-2", "initial_clearance_um": %s}', "float"),
        ("/valves", '{"valve_id": "N-3", "flight_cycles_at_install": %s}', "int"),
        (
            "/valves/N-1/oil-samples",
            '{"sample_id": "N-S", "sampled_at": "2025-01-01T00:00:00Z", '
            '"flight_cycles": %s, "contamination_standard": "GJB420B", '
            '"contamination_class": "6"}',
            "int",
        ),
        (
            "/valves/N-1/oil-samples",
            '{"sample_id": "N-S", "sampled_at": "2025-01-01T00:00:00Z", '
            '"flight_cycles": 5, "contamination_standard": "NAS1638", '
            '"particle_counts_per_100ml": {"5-15": %s}}',
            "count",
        ),
        (
            "/valves/N-1/oil-samples",
            '{"sample_id": "N-S", "sampled_at": %s, "flight_cycles": 5, '
            '"contamination_standard": "GJB420B", "contamination_class": "6"}',
            "time",
        ),
        ("/simulations/step-response", '{"current_ma": %s}', "float"),
        ("/simulations/step-response", '{"points": %s}', "int"),
        ("/simulations/pressure-current", '{"clearance_um": %s}', "float"),
        ("/service-life", '{"flights_per_maintenance": %s}', "int"),
        ("/erosion-rate", '{"distance_um": %s}', "float"),
        ("/erosion-rate", '{"distance_um": 50, "level": %s}', "float"),
        (
            "/valve-types",
            '{"type_id": "n", "parameter_overrides_si": {"spool.mass": %s}}',
            "float",
        ),
    ]
    extra = {
        "float": ["true", '"1"'],
        "int": ["true", '"5"', "12.5", "5e-1"],
        "count": ["true", '"16000"', "-1"],
        "time": ["0", "-0.0", "1e309", "true", "1735689600"],
    }
    for path, template, kind in templates:
        for number in [*NON_FINITE, *extra[kind]]:
            r = client.post(path, content=template % number, headers=headers)
            assert 400 <= r.status_code < 500, (path, number, r.status_code, r.text)
            assert_envelope(r, r.status_code)
    # A denormal that is 0 in SI units where the model needs a positive value.
    for path, body in [
        ("/simulations/step-response", '{"clearance_um": 1e-400}'),
        ("/simulations/step-response", '{"pulse_width_s": 5e-324}'),
        ("/simulations/pressure-current", '{"max_current_ma": 5e-324}'),
        ("/valves", '{"valve_id": "N-4", "initial_clearance_um": 5e-324}'),
    ]:
        r = client.post(path, content=body, headers=headers)
        assert 400 <= r.status_code < 500, (path, body, r.status_code, r.text)
    for query in [
        "at_flight_cycles=1e999",
        "at_flight_cycles=nan",
        "at_flight_cycles=-1",
        "at_flight_cycles=" + "9" * 40,
        "at_flight_cycles=12.5",
        "at_flight_cycles=true",
    ]:
        for what in ("clearance", "remaining-life"):
            r = client.get(f"/valves/N-1/{what}?{query}")
            assert 400 <= r.status_code < 500, (what, query, r.text)
    for query in ["current_ma=nan", "current_ma=inf", "duration_s=1e999", "points=1e3"]:
        r = client.get(f"/valves/N-1/simulated-response?{query}")
        assert 400 <= r.status_code < 500, (query, r.text)
    assert client.get("/valves/N-1/oil-samples").json()["count"] == 0
    assert [v["valve_id"] for v in client.get("/valves").json()["data"]] == ["N-1"]


@pytest.mark.parametrize("backend", ["sqlite"])
def test_internal_error_shows_no_traceback_or_path(
    make_client: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    from app.prognosis import valves

    secret = "boom in /work/main/app/prognosis/valves.py line 42: password=hunter2"

    def explode(*_args: Any, **_kwargs: Any) -> Any:
        raise RuntimeError(secret)

    monkeypatch.setattr(valves, "list_valves", explode)
    monkeypatch.setattr(valves, "create", explode)
    client = make_client(api_keys=(API_KEY,), raise_server_exceptions=False)
    app = client.app

    @app.get("/_boom")
    def boom() -> None:
        raise KeyError(secret)

    responses = [
        client.get("/valves"),
        client.post("/valves", json={"valve_id": "X-1"}, headers=AUTH),
        client.get("/_boom"),
    ]
    for r in responses:
        env = assert_envelope(r, 500, "InternalServerError")
        assert r.headers["content-type"].startswith("application/json")
        for leak in (
            "Traceback",
            "boom",
            "hunter2",
            "/work",
            ".py",
            'File "',
            "Error:",
        ):
            assert leak not in r.text, (leak, r.text)
        assert env["fields"] == []


@pytest.mark.parametrize("backend", ["sqlite"])
def test_no_lax_coercions(make_client: Any) -> None:
    """``true`` is no count, ``0`` no timestamp, ``12.5`` no cycle count; ``12.0``
    is the JSON integer 12 (JSON Schema says so) and is stored as 12."""
    client = make_client(api_keys=(API_KEY,))
    assert client.post("/valves", json={"valve_id": "L-1"}, headers=AUTH).is_success
    bad = [
        ("flight_cycles", True),
        ("flight_cycles", False),
        ("flight_cycles", "12"),
        ("flight_cycles", 12.5),
        ("flight_cycles", [12]),
        ("flight_cycles", None),
        ("sampled_at", 0),
        ("sampled_at", 1735689600),
        ("sampled_at", True),
        ("sampled_at", "2025-01-01"),
        ("sampled_at", "2025-01-01T10:00:00"),
        ("contamination_class", 6),
        ("contamination_class", True),
        ("contamination_standard", "gjb420b"),
        ("sample_id", 12),
    ]
    for field, value in bad:
        r = client.post(
            "/valves/L-1/oil-samples",
            json={**_sample("L-S", 12), field: value},
            headers=AUTH,
        )
        env = assert_envelope(r, 422, "UnprocessableInput")
        assert any(f["loc"][-1] == field for f in env["fields"]), (field, env)
        batch = {"samples": [{**_sample("L-S", 12, valve_id="L-1"), field: value}]}
        r = client.post("/oil-samples/batch", json=batch, headers=AUTH)
        env = assert_envelope(r, 422, "UnprocessableInput")
        assert env["fields"][0]["loc"][0] == 0, env
    for value in (True, "9000", 9000.5):
        r = client.patch("/valves/L-1", json={"flight_cycles": value}, headers=AUTH)
        assert_envelope(r, 422, "UnprocessableInput")
    for body in ({"points": True}, {"points": 401.5}, {"current_ma": True}):
        r = client.post("/simulations/step-response", json=body)
        assert_envelope(r, 422, "UnprocessableInput")
    assert client.get("/valves/L-1/oil-samples").json()["count"] == 0
    r = client.post("/valves/L-1/oil-samples", json=_sample("L-S", 12.0), headers=AUTH)
    assert r.status_code == 201, r.text
    stored = client.get("/valves/L-1/oil-samples").json()["data"][0]
    assert stored["flight_cycles"] == 12
    assert isinstance(stored["flight_cycles"], int)


def test_open_service_refuses_a_non_loopback_address(tmp_path: Any) -> None:
    """Without keys, ``serve`` will not bind a non-loopback address (192.0.2.1,
    TEST-NET-1: never an address of this machine, so a regression cannot expose
    anything either) unless told --insecure."""
    import os
    import subprocess

    from tests.reliability.conftest import VALVE_LIFE

    env = {k: v for k, v in os.environ.items() if not k.startswith("VALVE_LIFE_")}
    env["VALVE_LIFE_DATABASE_URL"] = f"sqlite:///{tmp_path / 'never.db'}"
    run = subprocess.run(
        [VALVE_LIFE, "serve", "--host", "192.0.2.1", "--port", "9"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 2, (run.returncode, run.stdout, run.stderr)
    assert "192.0.2.1" in run.stderr  # it says which address it refused
    assert not (tmp_path / "never.db").exists(), "it migrated before refusing"


@pytest.mark.slow
def test_open_service_says_so_and_keys_never_reach_the_log(
    fresh_db: Any, live_server: Any
) -> None:
    import httpx

    open_server = live_server(fresh_db("sqlite"), env={"VALVE_LIFE_API_KEYS": ""})
    assert "runs OPEN" in open_server.log_text()
    r = httpx.post(open_server.url + "/valves", json={"valve_id": "OPEN-1"})
    assert r.status_code == 201, r.text
    keyed = live_server(fresh_db("sqlite"))
    for headers in (AUTH, {"Authorization": "Bearer not-the-key"}):
        httpx.post(keyed.url + "/valves", json={"valve_id": "K-1"}, headers=headers)
    keyed.stop()
    log = keyed.log_text()
    assert "writes need a bearer key" in log
    assert API_KEY not in log
    assert "not-the-key" not in log


@pytest.mark.parametrize("backend", ["sqlite"])
def test_batch_one_sample_over_the_limit(make_client: Any) -> None:
    client = make_client(api_keys=(API_KEY,), max_batch_samples=5)
    assert client.post("/valves", json={"valve_id": "M-1"}, headers=AUTH).is_success
    items = [_sample(f"M-S{i}", 10 * i, valve_id="M-1") for i in range(6)]
    r = client.post("/oil-samples/batch", json={"samples": items}, headers=AUTH)
    assert_envelope(r, 413, "PayloadTooLarge")
    header = (
        "valve_id,sample_id,sampled_at,flight_cycles,contamination_standard,"
        "contamination_class\n"
    )
    rows = "".join(f"M-1,M-C{i},{TS},{10 * i},GJB420B,6\n" for i in range(6))
    r = client.post(
        "/oil-samples/batch",
        content=header + rows,
        headers={**AUTH, "Content-Type": "text/csv"},
    )
    assert_envelope(r, 413, "PayloadTooLarge")
    assert client.get("/valves/M-1/oil-samples").json()["count"] == 0
    r = client.post("/oil-samples/batch", json={"samples": items[:5]}, headers=AUTH)
    assert r.status_code == 201, r.text
    assert client.get("/valves/M-1/oil-samples").json()["count"] == 5
