def test_health(client, backend):
    r = client.get("/health")
    assert r.status_code == 200, r.text
    assert r.json()["database"] == backend
    assert client.get("/health/live").json() == {"status": "ok"}


def test_types(client):
    r = client.get("/valve-types")
    assert r.status_code == 200, r.text
    assert {t["type_id"] for t in r.json()["data"]} >= {"nfpsv-paper", "nfpsv-steel"}
