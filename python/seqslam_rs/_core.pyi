"""Type stubs of the compiled Rust extension (checked by ``mypy.stubtest``)."""

from collections.abc import Callable
from typing import Any, final

import numpy as np

__all__ = [
    "choices",
    "CompiledParams",
    "difference_matrix",
    "distance_matrix",
    "lower",
    "lower_step",
    "OnlineState",
    "match_descriptors",
    "match_frames",
    "match_matrix",
    "match_templates",
    "job_layout",
    "merge_jobs",
    "normalised_min_job",
    "run_job",
    "normalise_neighbourhood",
    "normalise_queries",
    "patch_normalise",
    "templates",
    "template_length",
    "search",
    "simd_levels",
    "trajectories",
    "shift_overlaps",
    "__version__",
    "MAX_CANDIDATES",
    "MAX_VALUE",
    "MAX_HOG_BINS",
    "MAX_HOG_SIDE",
]

__version__: str
MAX_CANDIDATES: int
MAX_VALUE: float
MAX_HOG_BINS: int
MAX_HOG_SIDE: int

@final
class CompiledParams:
    def __new__(cls, params: dict[str, Any]) -> CompiledParams: ...

def choices() -> list[tuple[str, list[str]]]: ...
def simd_levels() -> list[str]: ...
def patch_normalise(
    frames: np.ndarray, patch_size: int, mode: str, template_dtype: str, n_threads: int
) -> np.ndarray: ...
def templates(frames: np.ndarray, params: CompiledParams, simd: str, n_threads: int) -> np.ndarray: ...
def template_length(params: CompiledParams, height: int, width: int) -> int: ...
def difference_matrix(
    reference: np.ndarray, query: np.ndarray, params: CompiledParams, simd: str, n_threads: int
) -> np.ndarray: ...
def normalise_neighbourhood(
    matrix: np.ndarray, r_window: int, mode: str, eps: float, simd: str, n_threads: int
) -> np.ndarray: ...
def normalise_queries(
    matrix: np.ndarray, q_window: int, eps: float, simd: str, n_threads: int
) -> np.ndarray: ...
def search(
    matrix: np.ndarray, params: CompiledParams, simd: str, n_threads: int
) -> dict[str, np.ndarray]: ...
def match_frames(
    reference: np.ndarray,
    query: np.ndarray,
    params: CompiledParams,
    keep_matrices: bool,
    max_memory: int,
    simd: str,
    n_threads: int,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, np.ndarray]: ...
def match_matrix(
    matrix: np.ndarray,
    params: CompiledParams,
    keep_matrices: bool,
    max_memory: int,
    simd: str,
    n_threads: int,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, np.ndarray]: ...
def match_templates(
    reference: np.ndarray,
    query: np.ndarray,
    params: CompiledParams,
    keep_matrices: bool,
    max_memory: int,
    simd: str,
    n_threads: int,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, np.ndarray]: ...
def match_descriptors(
    reference: np.ndarray,
    query: np.ndarray,
    metric: str,
    params: CompiledParams,
    keep_matrices: bool,
    max_memory: int,
    simd: str,
    n_threads: int,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, np.ndarray]: ...
#: ``(r_offset, n_ref, q_offset, n_query)``: where a task's templates sit in the map and traverse.
_Windows = tuple[int, int, int, int]
#: ``(q0, q1, a0, a1, max_memory)``: a task's queries, its reference shard and its budget.
_Job = tuple[int, int, int, int, int]

def normalised_min_job(
    reference: np.ndarray,
    query: np.ndarray,
    windows: _Windows,
    params: CompiledParams,
    job: _Job,
    simd: str,
    n_threads: int,
) -> float: ...
def run_job(
    reference: np.ndarray,
    query: np.ndarray,
    windows: _Windows,
    params: CompiledParams,
    job: _Job,
    shift: float | None,
    simd: str,
    n_threads: int,
) -> dict[str, np.ndarray]: ...
def job_layout(
    params: CompiledParams,
    n_ref: int,
    n_query: int,
    job: _Job,
    n_threads: int,
) -> dict[str, int]: ...
def merge_jobs(
    shards: list[tuple[int, int, dict[str, np.ndarray]]], params: CompiledParams
) -> dict[str, np.ndarray]: ...
#: One online step's result: ``(reference_index, velocity, score, ratio, matched)``.
_Step = tuple[int, float, float, float, bool]

def lower(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> dict[str, np.ndarray]: ...
def lower_step(a: _Step | None, b: _Step | None) -> _Step | None: ...
def distance_matrix(
    reference: np.ndarray, query: np.ndarray, metric: str, simd: str, n_threads: int
) -> np.ndarray: ...
def trajectories(params: CompiledParams) -> dict[str, Any]: ...
def shift_overlaps(params: CompiledParams) -> list[list[tuple[int, int, int, int, int]]]: ...

@final
class OnlineState:
    def __new__(
        cls,
        params: CompiledParams,
        d: int,
        mode: str,
        r_recent: int,
        tracking: tuple[int, int] | None = None,
    ) -> OnlineState: ...
    def step(
        self,
        map: np.ndarray | None,
        template: np.ndarray,
        allowed: list[bool] | None,
        simd: str,
        n_threads: int,
    ) -> tuple[int, float, float, float, bool] | None: ...
    @property
    def n_learned(self) -> int: ...
    @property
    def last_search(self) -> str | None: ...
    def shift(self, map: np.ndarray | None, reference: int, simd: str) -> int | None: ...
    def learned(self) -> np.ndarray: ...
