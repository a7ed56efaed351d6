"""Every record kind's void route comes from one factory (``_void_route``);
the measurement void, now one of them, documents exactly what it did before."""

from __future__ import annotations

from pathlib import Path

from app.core.config import Settings
from app.main import create_app


def test_the_measurement_void_keeps_its_openapi(tmp_path: Path) -> None:
    spec = create_app(Settings(database_url=f"sqlite:///{tmp_path}/x.db")).openapi()
    op = spec["paths"]["/measurements/{measurement_id}/void"]["post"]
    assert op["tags"] == ["measurements"]
    assert (
        op["operationId"] == "void_measurement_measurements__measurement_id__void_post"
    )
    assert op["summary"] == "Void a measurement (kept, excluded from every answer)"
    assert op["description"] == (
        "'shop' voids any measurement; a 'records' key the ones it posted."
    )
    assert op["x-required-roles"] == ["shop", "records", "admin"]
    assert op["x-role-notes"] == "'shop': every source; 'records': source 'bite' only."
    (param,) = op["parameters"]
    assert param["name"] == "measurement_id"
    assert param["schema"]["maxLength"] == 128
    assert param["schema"]["title"] == "Measurement Id"
    assert param["description"] == "Measurement id."
    assert sorted(op["responses"]) == sorted(
        ["200", "201", "401", "403", "404", "409", "413", "415", "422", "503"]
    )
    assert op["requestBody"]["content"]["application/json"]["schema"] == {
        "$ref": "#/components/schemas/VoidRequest"
    }
    # the records' voids keep theirs
    visit = spec["paths"]["/shop-visits/{visit_id}/void"]["post"]
    assert visit["tags"] == ["records"]
    assert "x-role-notes" not in visit
    assert visit["x-required-roles"] == ["shop", "admin"]
