"""One small interface over the inference engines that run the landmark models.

`load_model(path)` gives a callable `InferenceModel`: a float32 NCHW batch in, the model's
outputs (in the graph's output order) out. Two backends sit behind it:

- "onnxruntime": always installed; CPU provider, one intra-op thread, sequential execution,
  full graph optimisation ("all": constant folding, fusions and the NCHWc layout transform).
- "openvino": used when the optional `openvino` package is installed. It reads the same .onnx
  files and runs these depthwise-heavy mobile nets about 2.4x faster on one core here
  (bench/bench_landmarks.py), so "auto" prefers it.

Lanes: a model loaded with `lanes` > 1 keeps that many inference requests, one thread each, and
`run_many` runs independent inputs on them at once (the iris model's two eyes). Here that beats
one request on two threads (whose per-layer hand-offs cost about as much as the small layers):
both eyes in 2.5 ms against 3.8 ms with OpenVINO at a camera's 30 Hz pacing on an AVX-512 CPU
(4.3 against 6.5 on an AVX2 one), 4.1 ms against 12 ms back to back with onnxruntime
(bench/bench_iris_lanes.py). With one lane on OpenVINO, `pairs` runs two inputs as one batch of
two instead (bench/bench_iris_pairs.py: the iris model's CPU ×0.77–0.86 on one AVX2 core).

Precision: onnxruntime runs float32. OpenVINO takes `precision`: "f32" (the default), "bf16",
or "auto" (bf16 where the CPU computes it natively — AVX-512 BF16 or AMX — else f32); a CPU
without native bf16 runs "bf16" in f32, and the model's `precision` says so. On this
project's machines bf16 makes the tracking pipeline ~1.6x faster but moves the iris centres by
0.07 px median, 0.18 px p99 at a 17 px eye width (≈0.6° / 1.5° of gaze), so it is opt-in.
"int8" runs a post-training-quantized file (QuantizeLinear/DequantizeLinear pairs, made by
tools/quantize_models.py) with its quantized layers in int8 and the rest in f32; the model's
`precision` is "int8" only when the file holds quantized layers. onnxruntime takes neither bf16
nor int8 here (its int8 kernels ran these nets slower than its f32 ones: bench/bench_networks.py),
so the landmark stage gives it the f32 files (sender.landmarks.load_landmarker).

Input: a float32 NCHW RGB blob, or (`u8_range`, OpenVINO only) the uint8 NHWC BGR crop as OpenCV
cuts it, converted, reordered and scaled to the network's range inside the compiled graph
(`input_dtype` says which a model takes). The landmark stage uses it for the int8 iris model, whose
outputs it leaves bit for bit (bench/bench_u8_input.py; docs/sender.md, "Session 10").
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Protocol

import numpy as np

BACKENDS = ("onnxruntime", "openvino")
ORT_LEVELS = ("disable", "basic", "extended", "all")
PRECISIONS = ("auto", "f32", "bf16", "int8")


class InferenceModel(Protocol):
    backend: str
    precision: str  # "f32", "bf16" or "int8": what it actually computes in
    input_shape: tuple[int, ...]

    lanes: int  # how many inputs `run_many` runs at once
    pairs: bool  # whether `run_many` of two inputs is one batch-2 inference (one lane, OpenVINO)

    @property
    def input_dtype(self) -> type[np.generic]:
        """float32 (NCHW RGB blobs), or uint8 where the model was loaded with `u8_range` (NHWC BGR
        crops: OpenVINO converts, reorders and scales them inside the compiled graph)."""

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        """Run on one batch shaped like `input_shape` (of `input_dtype`); outputs in graph order."""

    def run_many(self, xs: Sequence[np.ndarray]) -> list[tuple[np.ndarray, ...]]:
        """Each input's outputs, in order; up to `lanes` of them computed at once."""

    def close(self) -> None:
        """Stop the lanes' worker threads (a model with one lane has none)."""


def available_backends() -> tuple[str, ...]:
    """The backends installed here, onnxruntime first."""
    have_ov = importlib.util.find_spec("openvino") is not None
    return ("onnxruntime", "openvino") if have_ov else ("onnxruntime",)


def resolve_backend(backend: str) -> str:
    """"auto" → the fastest installed backend (openvino if present); a named one is checked."""
    if backend == "auto":
        return "openvino" if "openvino" in available_backends() else "onnxruntime"
    if backend not in BACKENDS:
        raise ValueError(f"unknown inference backend {backend!r}; choose auto, "
                         + ", ".join(BACKENDS))
    if backend not in available_backends():
        raise ValueError(f"inference backend {backend!r} is not installed "
                         "(pip install openvino, or use onnxruntime)")
    return backend


def native_bf16() -> bool:
    """Whether OpenVINO computes bf16 natively on this CPU (AVX-512 BF16 or AMX); False
    without OpenVINO."""
    if "openvino" not in available_backends():
        return False
    import openvino as ov

    return "BF16" in ov.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES")


class OrtModel:
    """onnxruntime, CPU execution provider."""

    backend = "onnxruntime"
    precision = "f32"
    pairs = False
    input_dtype = np.float32

    def __init__(self, path: Path, threads: int = 1, optimization: str = "all", lanes: int = 1) -> None:
        import onnxruntime as ort

        if lanes < 1:
            raise ValueError("lanes must be at least 1")
        if optimization not in ORT_LEVELS:
            raise ValueError(f"optimization must be one of {', '.join(ORT_LEVELS)}")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = {
            "disable": ort.GraphOptimizationLevel.ORT_DISABLE_ALL,
            "basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
            "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
            "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
        }[optimization]
        # one session per lane: a session's run() releases the GIL, so lanes run in parallel
        self._sessions = [ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
                          for _ in range(lanes)]
        self._session = self._sessions[0]
        inp = self._session.get_inputs()[0]
        self._input = inp.name
        self.input_shape = tuple(int(d) for d in inp.shape)
        self.lanes = lanes
        self._pool = ThreadPoolExecutor(lanes - 1, thread_name_prefix="ort-lane") if lanes > 1 else None

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        return tuple(self._session.run(None, {self._input: x}))

    def run_many(self, xs: Sequence[np.ndarray]) -> list[tuple[np.ndarray, ...]]:
        out: list[tuple[np.ndarray, ...]] = []
        for i in range(0, len(xs), self.lanes):
            chunk = xs[i:i + self.lanes]
            # lanes 1.. on the pool, lane 0 on this thread meanwhile
            pool = self._pool  # None with one lane, when a chunk is one crop
            futures = [pool.submit(self._sessions[k].run, None, {self._input: x})
                       for k, x in enumerate(chunk) if k > 0] if pool is not None else []
            out.append(self(chunk[0]))
            out.extend(tuple(f.result()) for f in futures)
        return out

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()


def _runs_int8(compiled) -> bool:
    """Whether any layer of an OpenVINO compiled model computes in 8-bit integers."""
    return any(op.get_rt_info()["runtimePrecision"].astype(str) in ("i8", "u8")
               for op in compiled.get_runtime_model().get_ops())


def _read(core, path: Path, batch: int, u8_range: tuple[float, float] | None):
    """The .onnx file as an OpenVINO model for a batch of `batch`; with `u8_range` (lo, hi), one that
    takes uint8 NHWC BGR crops and turns them into the network's float32 NCHW RGB in [lo, hi] itself
    (a PrePostProcessor: OpenVINO does the conversion in its first layer, instead of
    cv2.dnn.blobFromImage's pass and float copy: docs/sender.md, "Session 10")."""
    import openvino as ov
    from openvino.preprocess import ColorFormat, PrePostProcessor

    model = core.read_model(str(path))
    if batch != 1:
        model.reshape({model.inputs[0].get_any_name(): [batch, *list(model.inputs[0].get_shape())[1:]]})
    if u8_range is None:
        return model
    lo, hi = u8_range
    ppp = PrePostProcessor(model)
    ppp.input().tensor().set_element_type(ov.Type.u8).set_layout(ov.Layout("NHWC")).set_color_format(ColorFormat.BGR)
    ppp.input().model().set_layout(ov.Layout("NCHW"))
    steps = ppp.input().preprocess().convert_element_type(ov.Type.f32).convert_color(ColorFormat.RGB)
    scale = (hi - lo) / 255.0
    if lo != 0.0:
        steps.mean(-lo / scale)  # (x - mean) / (1 / scale) = x * scale + lo
    steps.scale(1.0 / scale)
    return ppp.build()


class OpenVinoModel:
    """OpenVINO CPU plugin. One lane: latency mode, one stream on `threads` inference threads.
    More lanes: one stream and one infer request per lane, `threads` threads each. `pairs` (one
    lane only): a second copy of the network compiled for a batch of two, on which `run_many` runs
    two inputs as one inference — the iris model's two eyes on one core: ×0.88 the CPU time of two
    runs, the same outputs bit for bit (docs/sender.md, "Session 9")."""

    backend = "openvino"

    def __init__(self, path: Path, threads: int = 1, precision: str = "f32", lanes: int = 1,
                 pairs: bool = False, u8_range: tuple[float, float] | None = None) -> None:
        import openvino as ov

        if lanes < 1:
            raise ValueError("lanes must be at least 1")
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}")
        core = ov.Core()
        if precision == "auto":
            precision = "bf16" if native_bf16() else "f32"
        settings: dict[str, object] = {
            "INFERENCE_NUM_THREADS": threads * lanes,
            "NUM_STREAMS": lanes,
            # always explicit: left alone, OpenVINO picks bf16 by itself on BF16 CPUs
            "INFERENCE_PRECISION_HINT": "f32" if precision == "int8" else precision,
        }
        if lanes == 1:
            settings["PERFORMANCE_HINT"] = "LATENCY"  # the hint would override NUM_STREAMS > 1
        compiled = core.compile_model(_read(core, path, 1, u8_range), "CPU", settings)
        # a CPU without native bf16 (no AVX-512 BF16 or AMX) compiles f32 whatever was asked
        hinted = compiled.get_property("INFERENCE_PRECISION_HINT").get_type_name()
        # an int8 file's quantized layers run in 8 bits whatever the hint, the others in f32
        self.precision = "int8" if precision == "int8" and _runs_int8(compiled) else hinted
        self._requests = [compiled.create_infer_request() for _ in range(lanes)]
        self._request = self._requests[0]
        self._outputs = list(compiled.outputs)
        self._output_shapes = [tuple(int(d) for d in o.get_shape()) for o in self._outputs]
        self.input_shape = tuple(int(d) for d in compiled.inputs[0].get_shape())
        self.input_dtype = np.uint8 if u8_range is not None else np.float32
        self.lanes = lanes
        self._ov = ov
        self._pair = None
        if pairs and lanes == 1:
            self._pair = core.compile_model(_read(core, path, 2, u8_range), "CPU", settings).create_infer_request()
        self.pairs = self._pair is not None

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        # the request's own tensors, not infer()'s dict in and out: its input dispatch and
        # output dict cost ~0.1 ms of Python per call, 5 % of an iris run (bench in the commit)
        request = self._request
        data = np.ascontiguousarray(x, self.input_dtype)  # held here: the tensor only borrows it
        request.set_input_tensor(self._ov.Tensor(data, shared_memory=True))
        request.infer()
        return self._copied(request)

    def _copied(self, request) -> tuple[np.ndarray, ...]:
        # the request's output tensors are reused by its next run: copy them out
        return tuple(request.get_output_tensor(i).data.copy() for i in range(len(self._outputs)))

    def run_many(self, xs: Sequence[np.ndarray]) -> list[tuple[np.ndarray, ...]]:
        if self.lanes == 1:
            if self._pair is not None and len(xs) == 2:
                return self._run_pair(xs[0], xs[1])
            return [self(x) for x in xs]
        out: list[tuple[np.ndarray, ...]] = []
        for i in range(0, len(xs), self.lanes):
            busy = self._requests[:len(xs[i:i + self.lanes])]
            # held until the waits: each request reads its input's memory while it runs
            data = [np.ascontiguousarray(x, self.input_dtype) for x in xs[i:i + self.lanes]]
            for request, d in zip(busy, data, strict=True):
                request.set_input_tensor(self._ov.Tensor(d, shared_memory=True))
                request.start_async()
            for request in busy:
                request.wait()
                out.append(self._copied(request))
        return out

    def _run_pair(self, a: np.ndarray, b: np.ndarray) -> list[tuple[np.ndarray, ...]]:
        """Two inputs as one batch-2 inference; each one's outputs as a batch-1 run gives them."""
        request = self._pair
        assert request is not None
        data = np.concatenate([np.asarray(a, self.input_dtype), np.asarray(b, self.input_dtype)])
        request.set_input_tensor(self._ov.Tensor(data, shared_memory=True))
        request.infer()
        # the networks' own reshapes may fold the batch into a later axis ((1, 426) for two
        # (1, 213)): the two halves of each output, in order, are the two inputs' outputs
        both = [request.get_output_tensor(i).data.reshape(2, -1) for i in range(len(self._outputs))]
        return [tuple(o[k].reshape(shape).copy() for o, shape in zip(both, self._output_shapes, strict=True))
                for k in range(2)]

    def close(self) -> None:
        pass  # OpenVINO's stream threads belong to the compiled model and go with it


def load_model(path: Path, backend: str = "auto", *, threads: int = 1, lanes: int = 1,
               optimization: str = "all", precision: str = "f32", pairs: bool = False,
               u8_range: tuple[float, float] | None = None) -> InferenceModel:
    """Load an .onnx file for inference. `optimization` applies to onnxruntime, `precision`
    to OpenVINO (onnxruntime always runs float32, so "f32" and "auto" are what it takes);
    `lanes` parallel requests of `threads` threads each (see the module's docstring); `pairs`:
    with one lane on OpenVINO, two inputs to `run_many` run as one batch of two (`OpenVinoModel`);
    `u8_range` (OpenVINO only): the model takes uint8 NHWC BGR crops and scales them to the
    network's float32 RGB in [lo, hi] inside its graph (`input_dtype` says which it takes)."""
    chosen = resolve_backend(backend)
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}")
    if chosen == "openvino":
        return OpenVinoModel(path, threads, precision, lanes, pairs, u8_range)
    if u8_range is not None:
        raise ValueError("u8_range needs openvino (onnxruntime takes the float32 blob)")
    if precision in ("bf16", "int8"):
        raise ValueError(f"onnxruntime runs these models in f32 only ({precision} needs openvino)")
    return OrtModel(path, threads, optimization, lanes)


def parallel_threads(limit: int = 2) -> int:
    """Lanes for a model run on independent inputs at once (the iris model's two eyes), at most
    `limit` and at most the CPUs this process may use."""
    return max(1, min(limit, len(os.sched_getaffinity(0))))
