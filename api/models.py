"""Request and response models of the HTTP API (pydantic), units in the field names."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class ErrorBody(BaseModel):
    detail: str = Field(description="What was wrong, naming the field and the limit.")


class SceneByName(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(description="A shipped scene (e.g. office) or sionna:NAME.",
                      examples=["sionna:simple_street_canyon"], min_length=1, max_length=200)


class SceneInfo(BaseModel):
    id: str = Field(description="SHA-256 of everything that affects a result: an upload's "
                                "format and bytes, or a named scene's name, file and geometry.")
    name: str
    source: str = Field(description="The shipped or Sionna name, or 'upload'.")
    geometry_hash: str = Field("", description="SHA-256 of geometry and materials only.")
    triangles: int
    faces: int
    wedges: int
    bounds_m: list[list[float]] = Field(description="[[xmin, ymin, zmin], [xmax, ymax, zmax]] [m]")
    materials: list[str]
    warnings: list[str]
    branching: dict[str, float] | None = Field(None, description=(
        "Faces, wedges and the mean number of faces a face sees: the a-priori estimate "
        "of a request's path tree."))


class MaterialInfo(BaseModel):
    name: str
    revision: str
    validity_hz: list[list[float]] = Field(description="Frequency ranges [Hz] of each table row.")
    coefficients: list[list[float]] = Field(
        description="(a, b, c, d) per row: eps_r = a f_GHz^b, sigma = c f_GHz^d [S/m].")


JobStateName = Literal["queued", "running", "done", "failed", "cancelled"]


class JobAccepted(BaseModel):
    id: str
    state: JobStateName
    status_url: str


class JobStatus(BaseModel):
    id: str
    kind: str
    state: JobStateName
    progress: float = Field(ge=0, le=1)
    created: float = Field(description="Unix time [s].")
    started: float | None = None
    finished: float | None = None
    error: str | None = None
    timings: dict[str, float] | None = Field(None, description="Stage durations [s].")
