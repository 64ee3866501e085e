"""Ray: ``dmn-infer --engine ray`` and ``predict_dataset`` for Ray Data pipelines of one's own. The only module
of dmn_runtime that imports ray (the ``ray`` extra).

Each actor holds one model (``load_model``: its backend and precision chosen on the actor's node, by that CPU) with
its threads set to the actor's CPUs (Ray sets OMP_NUM_THREADS=1 in its workers, which onnxruntime's default would
not follow). Resources,
``plan_actors``: the actors together reserve at most the cluster's CPUs less one, so that Ray Data's own tasks
(reads, splits) always find a CPU; a pool that reserved every CPU waited forever on a 2-CPU machine.
"""
from __future__ import annotations

import contextlib
import logging
import math
import re
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence

import numpy as np
import ray

from dmn_runtime.running.pipeline import RunSummary, run_one
from dmn_runtime.registry import DEFAULT_MODEL
from dmn_runtime import errors
from dmn_runtime.errors import DmnError, InputError
from dmn_runtime.io.images import read_image
from dmn_runtime.model import load_model
from dmn_runtime.running.outputs import Outputs
from dmn_runtime.backends.providers import PROVIDER_CHOICES
from dmn_runtime.running.options import MAX_ACTORS, MAX_BATCH
from dmn_runtime.running.signals import signals_kept, until_stopped
from dmn_runtime.validation.choices import check_choice
from dmn_runtime.validation.messages import library_reason, speaks_to_commands, to_commands
from dmn_runtime.validation.numbers import check_number, check_optional, check_threads
from dmn_runtime.inputs.pairs import StereoPair, file_pair

GPU_PROVIDERS = ("cuda", "tensorrt")
RESERVED_CPUS = 1  # logical CPUs no actor reserves: Ray Data's read and split tasks run there
# Every actor pool's: an actor that dies (killed for memory, a crash in native code) fails the run, which says so
# in one line. Ray Data's default restarts it and reruns its task without end (a pair that crashes an actor crashes
# the next one too), and prints on every run a warning that such a restart may fail.
ACTOR_OPTIONS = {"max_restarts": 0}


@dataclass(frozen=True)
class ActorPlan:
    """The actor pool: how many actors, what each reserves from Ray, and the provider and threads it runs."""
    actors: int
    num_cpus: float  # logical CPUs each actor reserves (0 on a 1-CPU cluster)
    num_gpus: int    # GPUs each actor reserves (0 or 1)
    threads: int     # each actor's model's threads (ONNX Runtime's intra-op, OpenVINO's inference threads)
    provider: str    # the provider each actor asks load_model for
    note: str = ""   # why fewer actors run than were asked for ("" where none were cut)


def plan_actors(cpus: float, gpus: float, provider: str = "cpu", actors: int | None = None,
                threads: int | None = None) -> ActorPlan:
    """The actor pool for a cluster of ``cpus`` logical CPUs and ``gpus`` GPUs.

    CPU actors (provider cpu, or auto without GPUs): at most one per CPU beyond the reserved one (at least one);
    GPU actors (cuda, tensorrt, or auto with GPUs): one GPU each, at most one per GPU. Either way the actors
    together reserve at most ``cpus - RESERVED_CPUS`` CPUs (each min(threads, that share)), so that a read task
    can always run. Threads default to the whole CPUs of an actor's share, at least 1. ``provider``, ``actors`` and
    ``threads`` are checked by the caller (dmn-infer's plan, ``predict_dataset``'s door); the cluster's figures, as
    Ray gives them, here.
    """
    cpus = check_number(cpus, "the Ray cluster's CPUs", minimum=0, min_open=True)
    gpus = check_number(gpus, "the Ray cluster's GPUs", minimum=0)
    spare = max(cpus - RESERVED_CPUS, 0.0)
    on_gpu = provider in GPU_PROVIDERS or (provider == "auto" and gpus >= 1)
    if on_gpu:
        if gpus < 1:
            raise InputError(f"--provider {provider}: the Ray cluster has no GPU")
        most, unit = math.floor(gpus), "GPU"
    else:
        most, unit = max(1, math.floor(spare / (threads or 1))), "CPU"
    count = min(actors or most, most)
    note = "" if count == (actors or most) else (
        f"--actors {actors} cut to {count}: the cluster has room for {count} {unit} actor{'s' * (count > 1)} "
        f"({cpus:g} CPUs, {RESERVED_CPUS} kept for Ray Data's tasks; {gpus:g} GPU{'s' * (gpus != 1)})")
    share = math.floor(spare / count * 10000) / 10000  # Ray's resolution is 1e-4
    threads = threads or max(1, math.floor(share))
    return ActorPlan(count, min(float(threads), share), int(on_gpu), threads,
                     provider if on_gpu or provider == "cpu" else "cpu", note)


def _image(value) -> np.ndarray:
    """A path (str) -> the image read from it; an image array is returned as it is."""
    return read_image(Path(value)) if isinstance(value, (str, Path)) else np.asarray(value)


class DisparityPredictor:
    """Ray Data callable class: a batch with ``left`` and ``right`` columns (uint8/uint16 H x W[, C] images or
    image paths) -> the batch with ``output`` added, float32 H x W disparity in px per row."""

    def __init__(self, model: str = DEFAULT_MODEL, provider: str = "cpu", threads: int | None = None,
                 max_disparity: float | None = None, scale: float = 1.0, left: str = "left", right: str = "right",
                 output: str = "disparity", backend: str = "auto", precision: str = "auto"):
        self.model = load_model(model, provider=provider, backend=backend, precision=precision, threads=threads,
                                max_disparity=max_disparity)
        self.scale, self.left, self.right, self.output = scale, left, right, output

    def __call__(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        disparities = [self.model.predict(_image(left), _image(right), scale=self.scale)
                       for left, right in zip(batch[self.left], batch[self.right])]
        return {**batch, self.output: disparities}


def _cluster() -> tuple[float, float]:
    """(CPUs, GPUs) of the Ray cluster, starting a local one where none is connected (as Ray Data would)."""
    if not ray.is_initialized():
        _start(None)
    resources = ray.cluster_resources()
    return float(resources.get("CPU", 0)), float(resources.get("GPU", 0))


@contextlib.contextmanager
def _ray_deprecations_ignored() -> Iterator[None]:
    """Ray's deprecation warnings, about how this module calls it (``max_restarts`` as a keyword in Ray 2.61) or
    about its own settings, say nothing to the user; under ``PYTHONWARNINGS=error`` they stopped every run."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        yield


def predict_dataset(ds: "ray.data.Dataset", model: str = DEFAULT_MODEL, *, provider: str = "cpu",
                    backend: str = "auto", precision: str = "auto", actors: int | None = None,
                    threads: int | None = None, batch: int = 4, scale: float = 1.0,
                    max_disparity: float | None = None, left: str = "left", right: str = "right",
                    output: str = "disparity") -> "ray.data.Dataset":
    """A dataset with ``left`` and ``right`` columns (uint8/uint16 H x W[, C] images, or image paths) -> a lazy
    dataset with ``output`` added: float32 H x W disparity in px per row, on a pool of ``plan_actors`` actors, each
    in the variant ``backend`` and ``precision`` choose on its node (``load_model``).

    A bad row raises a DmnError naming the problem when the dataset runs (a path names its file). Every argument is
    checked here, before any work.
    """
    batch = check_number(batch, "batch", minimum=1, maximum=MAX_BATCH, whole=True)
    provider = check_choice(provider, "provider", PROVIDER_CHOICES)
    actors = check_optional(actors, "actors", minimum=1, maximum=MAX_ACTORS, whole=True)
    threads = check_threads(threads)
    # a bad model or request fails here, not in an actor
    load_model(model, provider="cpu", backend=backend, precision=precision, max_disparity=max_disparity)
    plan = plan_actors(*_cluster(), provider, actors, threads)
    with _ray_deprecations_ignored():
        return ds.map_batches(
            DisparityPredictor, fn_constructor_kwargs=dict(model=str(model), provider=plan.provider, backend=backend,
                                                           precision=precision, threads=plan.threads,
                                                           max_disparity=max_disparity, scale=scale, left=left,
                                                           right=right, output=output),
            batch_size=batch, batch_format="numpy", compute=ray.data.ActorPoolStrategy(size=plan.actors),
            num_cpus=plan.num_cpus, num_gpus=plan.num_gpus, **ACTOR_OPTIONS)


class PairWriter(DisparityPredictor):
    """The ray engine's callable class: rows of pairs (name, label, left, right paths) -> their files written
    into ``folders`` by the local engine's ``run_one``; each row comes back with its failure line ('' = done)."""

    def __init__(self, folders: Outputs, commands: bool, **model_options):
        self._audience = contextlib.ExitStack()  # the actor speaks as its driver: a command's flags, or the API's
        if commands:
            self._audience.enter_context(to_commands())
        super().__init__(**model_options)
        self.folders = folders

    def __call__(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        failures = [run_one(self.model, file_pair(Path(left), Path(right), name, label), self.folders,
                            scale=self.scale) or ""
                    for name, label, left, right in zip(batch["name"], batch["label"], batch["left"], batch["right"])]
        return {"name": batch["name"], "failure": np.array(failures, dtype=object),
                "provider": np.array([self.model.provider] * len(failures), dtype=object)}


@dataclass(frozen=True)
class RayJob:
    """How the ray engine runs: ``plan_for(cpus, gpus)`` picks the actors, each loads its model with
    ``model_options`` (load_model's, and ``scale``); ``address`` None starts a local cluster for the run; each task
    takes ``batch`` pairs."""
    plan_for: Callable[[float, float], ActorPlan]
    model_options: dict
    address: str | None = None
    batch: int = 4


@dataclass
class RayRun:
    """What the ray engine did: the summary, the provider the actors ran on, and where the time went."""
    summary: RunSummary
    provider: str
    cluster_seconds: float      # connecting to, or starting, the cluster
    first_result_seconds: float | None  # from submitting the work to the first pair back (actors start, models
    # load); None where no pair came back


@contextlib.contextmanager
def _no_stop_handlers_of_rays() -> Iterator[None]:
    """Within (ray.init in this driver): Ray installs none of its handlers for the stop signals, so that a SIGTERM
    during its start meets the run's own (``signals_stop``: the run ends and says so in one line, exit 143): not its
    Python ones (ray.init's exits 15, its local node's kills its processes and exits 1), installed through
    ``ray._private.utils.set_sigterm_handler``, and not its native failure-signal handler (abseil's: a stack dump,
    then an abort 3 s later, exit 134), which Ray's RAY_DISABLE_FAILURE_SIGNAL_HANDLER turns off and the driver's
    core worker reads from ``ray_constants`` as ray.init makes it (Ray 2.61); Ray's workers keep theirs."""
    from ray._private import ray_constants, utils

    saved = utils.set_sigterm_handler, ray_constants.RAY_DISABLE_FAILURE_SIGNAL_HANDLER
    utils.set_sigterm_handler = lambda handler: None
    ray_constants.RAY_DISABLE_FAILURE_SIGNAL_HANDLER = True
    try:
        yield
    finally:
        utils.set_sigterm_handler, ray_constants.RAY_DISABLE_FAILURE_SIGNAL_HANDLER = saved


def _start(address: str | None) -> bool:
    """Connect to ``address`` (None: start a local cluster), quietly -> False where this process already was."""
    if ray.is_initialized():
        return False
    try:
        with signals_kept(), _no_stop_handlers_of_rays():  # the run's handlers hold through ray.init
            ray.init(address=address, include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
    except Exception as error:  # ray.init raises plain Exception too (a local node that did not start in 30 s)
        where = "a local Ray cluster" if address is None else f"the Ray cluster at {address}"
        raise InputError(f"cannot reach {where} ({library_reason(error, 200)})") from None
    return True


def _carried_error(error: Exception) -> DmnError | None:
    """The DmnError a Ray error carries, or None: its cause, or, where Ray kept only the text (an actor whose
    model did not load: ActorDiedError), the dmn_runtime error its traceback ends with."""
    if isinstance(getattr(error, "cause", None), DmnError):
        return error.cause
    named = re.findall(r"^dmn_runtime\.errors\.(\w+): (.*)$", str(error), re.MULTILINE)
    kind = getattr(errors, named[-1][0], None) if named else None
    return kind(named[-1][1]) if isinstance(kind, type) and issubclass(kind, DmnError) else None


def _rows(pairs: list[StereoPair], folders: Outputs, job: RayJob, plan: ActorPlan) -> "ray.data.Dataset":
    """The pairs as a lazy dataset of their failure lines, on the actor pool of ``plan``."""
    rows = [{"name": pair.name, "label": pair.label, "left": str(Path(pair.paths[0]).absolute()),
             "right": str(Path(pair.paths[1]).absolute())} for pair in pairs]
    absolute = replace(folders, **{kind: path.absolute() for kind, path in folders.paths.items()})
    return ray.data.from_items(rows).map_batches(
        PairWriter, fn_constructor_kwargs=dict(folders=absolute, commands=speaks_to_commands(),
                                               provider=plan.provider, threads=plan.threads, **job.model_options),
        batch_size=job.batch, batch_format="numpy", compute=ray.data.ActorPoolStrategy(size=plan.actors),
        num_cpus=plan.num_cpus, num_gpus=plan.num_gpus, **ACTOR_OPTIONS)


def _collect(results: "ray.data.Dataset", progress: Callable[[Iterable[dict]], Iterator[dict]],
             summary: RunSummary) -> tuple[set[str], float | None]:
    """Count each row back into ``summary`` -> (the providers the actors ran on, s to the first row or None); a Ray error
    that carries a DmnError is raised as that error."""
    providers, first, submitted = set(), None, time.perf_counter()
    # Ray Data logs a failure's whole stack on the console before raising it; this engine reports it itself.
    data_logger = logging.getLogger("ray.data")
    level = data_logger.level
    data_logger.setLevel(logging.CRITICAL)
    try:
        for row in progress(results.iter_rows()):
            first = time.perf_counter() - submitted if first is None else first
            providers.add(row["provider"])
            if row["failure"]:
                summary.failures.append(row["failure"])
            else:
                summary.done += 1
    except ray.exceptions.RayError as error:
        carried = _carried_error(error)
        if carried is None:
            raise DmnError(f"the Ray run failed: {library_reason(error)}") from None
        raise carried from None
    finally:
        data_logger.setLevel(level)
    summary.seconds = time.perf_counter() - submitted
    return providers, first


def run_pairs_on_ray(pairs: list[StereoPair], folders: Outputs, *, job: RayJob,
                     progress: Callable[[Iterable[dict]], Iterator[dict]] = iter,
                     note: Callable[[str], None] = print, heard: Sequence[str] = ()) -> RayRun:
    """Image-file pairs into ``folders`` (files <name><folders.suffix>) on a Ray cluster -> RayRun.

    ``job.address`` None starts a local cluster for this call and stops it after; otherwise it is joined and left
    running (a process already connected to Ray runs there and stays connected). Paths travel as absolute paths
    (workers may run elsewhere: inputs and outputs must be on a file system every node sees). Ray Data's progress
    bars are off: ``progress`` shows the pairs instead. A stop signal's name in ``heard`` (``signals_stop``) ends the
    run after the rows already back; one heard while the cluster starts starts no actor.
    """
    with _ray_deprecations_ignored():  # job.batch: checked by dmn-infer's plan
        return _run_on_cluster(pairs, folders, job, lambda rows: progress(until_stopped(rows, heard)), note, heard)


def _run_on_cluster(pairs: list[StereoPair], folders: Outputs, job: RayJob,
                    progress: Callable[[Iterable[dict]], Iterator[dict]], note: Callable[[str], None],
                    heard: Sequence[str]) -> RayRun:
    """``run_pairs_on_ray``'s run."""
    context = ray.data.DataContext.get_current()
    context.enable_progress_bars = False
    context.print_on_execution_start = False
    start = time.perf_counter()
    connected = _start(job.address)
    try:
        cluster_seconds = time.perf_counter() - start
        if heard:  # stopped while the cluster started
            return RayRun(RunSummary(), "", cluster_seconds, None)
        cpus, gpus = _cluster()
        plan = job.plan_for(cpus, gpus)
        note(f"ray: {'local cluster' if job.address is None else job.address} of {cpus:g} CPUs, "
             f"{gpus:g} GPU{'s' * (gpus != 1)}; "
             f"{plan.actors} actor{'s' * (plan.actors > 1)} ({plan.num_cpus:g} CPU, {plan.num_gpus} GPU, "
             f"{plan.threads} thread{'s' * (plan.threads > 1)} each), batches of {job.batch}")
        if plan.note:
            note(f"note: {plan.note}")
        summary = RunSummary()
        providers, first = _collect(_rows(pairs, folders, job, plan), progress, summary)
        return RayRun(summary, ", ".join(sorted(providers)) or plan.provider, cluster_seconds, first)
    finally:
        if connected:
            ray.shutdown()
