"""PyTorch eager timings of the network on one torch device, for a GPU where onnxruntime-gpu is not installed.

``python -m dmn_bench.torch_timing --device cuda --dtype float32 --dtype float16 --json out.json`` times the
layer-for-layer network and the exported rewrite (``FastDenseMapNet``) per dtype at the paper's presets, batch 1,
against the paper's claims; ``bench/gpu_check.sh`` runs it.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from pathlib import Path

import click

from dmn_runtime.cli.common import COMMAND_SETTINGS, options_of, reports_errors
from dmn_runtime.extras import require_modules
from dmn_runtime.io.reports import report_output
from dmn_runtime.options import Option, checked, choice, path
from dmn_runtime.registry import model_inputs
from dmn_runtime.validation.choices import check_given_once
from dmn_runtime.validation.paths import check_paths

from dmn_bench.harness import Budget, make_row, time_calls
from dmn_bench.plan import ITERS, RESOLUTIONS, WARMUP, Run, plan_runs

DTYPES = ("float32", "float16", "bfloat16")


def torch_rows(runs: list[Run], *, device: str, dtypes: tuple[str, ...], budget: Budget) -> list[dict]:
    """dmn-bench rows (variant plain or fast, provider torch-<device>, dtype in ``extra``), batch 1, per
    run x variant x dtype; CUDA calls are synchronised, so each time is a whole frame."""
    import torch

    from dmn_export.checkpoint import bundled_checkpoint, load_checkpoint
    from dmn_export.fast import FastDenseMapNet


    synchronize = torch.cuda.synchronize if torch.device(device).type == "cuda" else (lambda: None)
    rows = []
    for run in runs:
        model, _ = load_checkpoint(bundled_checkpoint(run.model))
        for variant, network in (("plain", model), ("fast", FastDenseMapNet(model))):
            for dtype in dtypes:
                # A copy per dtype: converting in place would leave the next variant's weights rounded.
                converted = copy.deepcopy(network).to(device, getattr(torch, dtype)).eval()
                x = torch.rand(1, model.in_channels, run.height, run.width, device=device,
                               dtype=getattr(torch, dtype))

                def call():
                    converted(x, x)
                    synchronize()
                with torch.inference_mode():
                    seconds = time_calls(call, budget)
                row = make_row(run.resolution, seconds, batch=1, provider=f"torch-{device}", threads=None,
                               variant=variant, model=run.model)
                row.extra["dtype"] = dtype
                rows.append(row.as_dict())
    return rows


@dataclass(frozen=True, kw_only=True)
class TorchTimingOptions:
    """The command line, each option declared once (dmn-bench's where they are dmn-bench's: ``dmn_bench.plan``): the
    click command is built from this record and ``main`` checks it once (``options.checked``)."""
    resolutions: tuple[str, ...] = replace(RESOLUTIONS, help="Resolution, repeatable. [the presets]").field()
    model: str | None = Option(flag="--model", metavar="NAME", help="Bundled model for every resolution.").field()
    device: str = Option(flag="--device", default="cuda", show_default=True,
                         help="A torch device: cuda, cuda:1, cpu.").field()
    dtypes: tuple[str, ...] = choice("--dtype", DTYPES, multiple=True, help="Repeatable. [float32]").field()
    warmup: int = replace(WARMUP, default=10).field()
    iters: int = replace(ITERS, default=100, show_default=True, help=None).field()
    json_path: Path | None = path("--json", "Write the rows as JSON.").field()


@click.command(**COMMAND_SETTINGS)
@options_of(TorchTimingOptions)
@reports_errors
def main(**given) -> None:
    """The layer-for-layer network and its rewrite timed in PyTorch eager on --device, per --dtype."""
    options = checked(TorchTimingOptions(**given))
    runs = plan_runs(options.resolutions, None if options.resolutions else "all", options.model)
    check_given_once([run.resolution for run in runs], "--res")  # as dmn-bench: 64x32 and 64X32 are one size
    if options.json_path is not None:  # never over an input, nor a file of another kind (an image given by mistake)
        check_paths([entry for model in dict.fromkeys(run.model for run in runs)
                     for entry in model_inputs("--model", model)], [report_output("--json", options.json_path)])
    require_modules("dmn_bench.torch_timing", "export", "torch")
    import torch

    from dmn_export.training.loop import resolve_device
    from dmn_runtime.io.reports import write_json

    device = resolve_device(options.device)  # before any work: a device torch cannot read or does not see
    budget = Budget(warmup=options.warmup, iterations=options.iters)
    rows = torch_rows(runs, device=device, dtypes=options.dtypes or ("float32",), budget=budget)
    for row in rows:
        ratio = "" if row["ratio_to_claim"] is None else f" ({row['ratio_to_claim']:.1f}x the paper)"
        click.echo(f"{row['resolution']} {row['variant']:5s} {row['extra']['dtype']:8s} {row['hz']:8.1f} Hz, "
                   f"p50 {row['p50_ms']:.2f} ms{ratio}")
    if options.json_path:
        name = torch.cuda.get_device_name(device) if torch.device(device).type == "cuda" else device
        write_json(options.json_path, {"device": name, "torch": torch.__version__, "results": rows})


if __name__ == "__main__":
    main()
