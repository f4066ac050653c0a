"""The training loop behind ``flowviz train`` (single process, or DDP under torchrun).

Reproducibility: every random choice of step ``s`` on rank ``r`` (which pairs, which
augmentation) comes from a generator seeded with ``(seed, s, r)``, and the Adam state is in
the checkpoint, so a run resumed from its checkpoint after a kill gives the same weights as an
uninterrupted run of the same seed.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from torch.nn.parallel import DistributedDataParallel

from flowcore.errors import FlowvizError
from flowcore.fileio import atomic_write_text
from flowcore.grid.spec import GridSpec
from flowcore.losses import compute_losses
from flowcore.model import build_model
from flowcore.train.blur import blur_layers
from flowcore.train.checkpoint import load_checkpoint, save_checkpoint
from flowcore.train.config import TrainConfig, save_train_config
from flowcore.train.data import PairSource
from flowcore.train.distill import distill_batch, distill_target, distill_weight, teacher_residual
from flowcore.train.distributed import DistInfo, barrier, device_for, init_distributed, shutdown

LATEST = "checkpoint.pt"
FINAL = "final.pt"
LOG = "train_log.jsonl"


@dataclass(frozen=True)
class TrainSummary:
    out_dir: Path
    steps_done: int
    total_steps: int
    final_checkpoint: Path | None
    last_terms: dict[str, float]
    initial_params_sha256: str = ""
    final_params_sha256: str = ""


def total_steps_for(config: TrainConfig, n_pairs: int, world_size: int, steps: int | None) -> int:
    """``--steps`` beats ``schedule.max_steps`` beats the paper's epochs over the pairs."""
    if steps is not None:
        return int(steps)
    if config.schedule.max_steps is not None:
        return int(config.schedule.max_steps)
    per_step = config.schedule.batch_size * world_size
    return config.schedule.epochs * max(1, math.ceil(n_pairs / per_step))


def train(
    config: TrainConfig,
    out_dir: str | Path,
    *,
    steps: int | None = None,
    device: str = "cpu",
    resume: bool = False,
    progress: bool = True,
    source: PairSource | None = None,
    stop_after: int | None = None,
) -> TrainSummary:
    """Train per ``config`` into ``out_dir``; see the module docstring for the guarantees.

    ``stop_after`` ends this invocation after that many steps (checkpointed) without
    changing the schedule, which is laid over the full step count; ``resume`` continues.
    """
    out_dir = Path(out_dir)
    info = init_distributed(device)
    try:
        return _train(
            config,
            out_dir,
            info,
            steps=steps,
            device=device,
            resume=resume,
            progress=progress,
            source=source,
            stop_after=stop_after,
        )
    finally:
        shutdown(info)


def _train(
    config, out_dir, info: DistInfo, *, steps, device, resume, progress, source, stop_after=None
) -> TrainSummary:
    dev = device_for(device, info)
    if config.run.num_threads > 0:
        torch.set_num_threads(config.run.num_threads)
    torch.manual_seed(config.run.seed)  # identical initial weights on every rank
    from_config = source is None  # a source built here from the config, not a caller's
    source = source or PairSource(
        config.data,
        config.grid,
        augment=config.augment,
        proxy=config.proxy,
        teacher=config.teacher,
    )
    total = total_steps_for(config, len(source), info.world_size, steps)
    batches = _batches_for(config, source, info, from_config=from_config)
    # The loss sees the training window. Its rigid fit is a full SE(2), so a window off
    # the sensor's centre changes only where t is expressed, never the motion flow.
    loss_spec = config.grid
    if config.data.crop_cells is not None:
        loss_spec = GridSpec(
            extent_m=config.data.crop_cells * config.grid.cell_m, cell_m=config.grid.cell_m
        )

    model = build_model(config.model).to(dev)
    opt = torch.optim.Adam(
        model.parameters(),
        lr=config.schedule.lr,
        betas=tuple(config.schedule.betas),
        weight_decay=config.schedule.weight_decay,
    )
    start = 0
    ckpt_path = out_dir / LATEST
    if resume and ckpt_path.is_file():
        ckpt = load_checkpoint(ckpt_path, expect_model=config.model)
        from flowcore.train.resume import resume_state

        model.load_state_dict(ckpt.model_state)
        start = resume_state(ckpt, {"optimizer": opt})
    else:
        if resume and info.is_main:
            print(
                f"flowviz train: no checkpoint in {out_dir}, starting from step 0", file=sys.stderr
            )
        if config.run.init_checkpoint is not None:
            # every rank loads the same file, so DDP starts from identical weights
            model.load_state_dict(init_state(config.run.init_checkpoint, config.model))
    net = DistributedDataParallel(model) if info.enabled else model
    teacher = _load_teacher(config, dev) if config.distill.enabled else None
    mimic_net = _load_frozen(config.mimic.network, dev) if config.mimic.enabled else None

    if info.is_main:
        out_dir.mkdir(parents=True, exist_ok=True)
        save_train_config(config, out_dir / "config.yaml")
        truncate_log(out_dir / LOG, keep_below=start)
    barrier(info)

    bar = None
    if progress and info.is_main:
        from tqdm import tqdm

        bar = tqdm(
            total=total, initial=start, desc=f"train {config.name}", unit="step", file=sys.stderr
        )
    last_terms: dict[str, float] = {}
    skipped = 0
    initial_sha = parameter_sha256(model)
    end = total if stop_after is None else min(total, start + stop_after)
    # recorded in every checkpoint: the run's name and training window (inference tiles)
    meta = {"name": config.name, "crop_cells": config.data.crop_cells}
    use_bf16 = _use_bf16(config.run.bf16, dev)
    if use_bf16 and info.is_main:
        print(f"flowviz train: {config.name}: bf16 autocast on", file=sys.stderr)
    for step in range(start, end):
        t0 = time.perf_counter()
        frac = step / max(1, total)
        in_proxy = config.proxy.enabled and step < config.proxy.steps
        lr = config.proxy.lr if in_proxy else config.schedule.lr_at(frac)
        for g in opt.param_groups:
            g["lr"] = lr
        sigma = config.blur.sigma_at(frac)
        draw = dict(
            batch_size=config.schedule.batch_size,
            rank=info.rank,
            world_size=info.world_size,
            seed=config.run.seed,
        )
        if teacher is not None:
            dbatch = distill_batch(source, step, config.distill, **draw)
            batch = (dbatch.g1, dbatch.g2, dbatch.occ_1, dbatch.occ_2)
        else:
            batch = batches.batch(
                step, with_proxy=in_proxy, with_teacher=config.teacher.enabled, **draw
            )
        g1, g2, occ1, occ2 = (t.to(dev) for t in batch[:4])
        g1b, g2b = blur_layers(g1, sigma), blur_layers(g2, sigma)
        net.train()
        with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=use_bf16):
            # both directions in one pass of 2B pairs: the same flows as two passes (the
            # network has no batch statistics), at a better use of the cores
            if config.run.directions_in_one_pass and net is model:
                # the shared encoder sees each grid once (FlowNetC.forward_pair)
                flows_fw, flows_bw = model.forward_pair(g1b, g2b)
            elif config.run.directions_in_one_pass:  # DDP wraps forward only
                flows = net(torch.cat([g1b, g2b]), torch.cat([g2b, g1b]))
                n_fw = g1b.shape[0]
                flows_fw = [f[:n_fw] for f in flows]
                flows_bw = [f[n_fw:] for f in flows]
            else:
                flows_fw = net(g1b, g2b)
                flows_bw = net(g2b, g1b)
        if use_bf16:
            flows_fw = [f.float() for f in flows_fw]
            flows_bw = [f.float() for f in flows_bw]
        if in_proxy:
            result = _proxy_result(flows_fw, flows_bw, [t.to(dev) for t in batch[4:]], config)
        else:
            result = compute_losses(
                g1b,
                g2b,
                flows_fw,
                flows_bw,
                occupancy_1=occ1,
                occupancy_2=occ2,
                config=config.loss,
                spec=loss_spec,
            )
            if config.teacher.enabled:
                result = _with_teacher(
                    result, flows_fw, [t.to(dev) for t in batch[4:]], config, loss_spec
                )
            if teacher is not None:
                result = _with_distill(
                    result, flows_fw, teacher, dbatch, g1b, occ1, sigma, config, dev
                )
            if mimic_net is not None:
                result = _with_mimic(
                    result, flows_fw, flows_bw, mimic_net, g1b, g2b, config, use_bf16
                )
        opt.zero_grad(set_to_none=True)
        if not _all_finite(result.total, info):
            skipped += 1  # a non-finite loss never reaches the weights
            if skipped > 10:
                raise FlowvizError(
                    f"training diverged: non-finite loss at {skipped} steps (last step {step})"
                )
            continue
        result.total.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), config.schedule.grad_clip_norm)
        opt.step()
        last_terms = {k: float(v.detach()) for k, v in result.terms.items()}
        done = step + 1
        if info.is_main:
            if done % config.run.log_every == 0 or done == total:
                rec = {
                    "step": done,
                    "loss": float(result.total.detach()),
                    **last_terms,
                    "lr": lr,
                    "blur_sigma_cells": sigma,
                    "step_s": round(time.perf_counter() - t0, 4),
                }
                with open(out_dir / LOG, "a") as f:
                    f.write(json.dumps(rec) + "\n")
            if done % config.run.checkpoint_every == 0 or done in (total, end):
                save_checkpoint(
                    ckpt_path,
                    model,
                    config.model,
                    optimizer=opt.state_dict(),
                    step=done,
                    **meta,
                )
            if config.run.keep_every is not None and done % config.run.keep_every == 0:
                save_checkpoint(
                    out_dir / f"step_{done:06d}.pt",
                    model,
                    config.model,
                    step=done,
                    **meta,
                )
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{float(result.total.detach()):.4f}")
    final = None
    if info.is_main and end == total:
        final = save_checkpoint(
            out_dir / FINAL,
            model,
            config.model,
            step=total,
            **meta,
        )
        if bar is not None:
            bar.close()
    barrier(info)
    return TrainSummary(
        out_dir, end - start, total, final, last_terms, initial_sha, parameter_sha256(model)
    )


def _batches_for(config: TrainConfig, source, info, *, from_config: bool):
    """Where the steps' batches come from: the precomputed sample store when
    ``data.precompute_samples_per_pair`` is set (built by the main rank first, then
    opened by every rank), else the pair source itself. Worker processes rebuild the
    source from the config, so a caller's own source is precomputed in this process."""
    k = config.data.precompute_samples_per_pair
    if k == 0 or config.distill.enabled or not isinstance(source, PairSource):
        return source
    import os

    from flowcore.train.store import build_store

    workers = (os.cpu_count() or 1) if from_config else 1
    store = None
    if info.is_main:
        store = build_store(config, samples_per_pair=k, source=source, workers=workers)
    barrier(info)
    if store is None:
        store = build_store(config, samples_per_pair=k, source=source, progress=False)
    return store


@dataclass(frozen=True)
class _StepResult:
    total: torch.Tensor
    terms: dict[str, torch.Tensor]


def _load_teacher(config: TrainConfig, dev) -> torch.nn.Module:
    """The distillation teacher (:class:`flowcore.train.config.DistillConfig`), frozen."""
    return _load_frozen(config.distill.teacher, dev)


def _load_frozen(path: str, dev) -> torch.nn.Module:
    """The network of checkpoint ``path`` (or a shipped network's name), frozen, in eval
    mode."""
    from flowcore.train.checkpoint import load_model

    net, _ = load_model(_checkpoint_path(path))
    for p in net.parameters():
        p.requires_grad_(False)
    return net.to(dev).eval()


def _with_mimic(
    result, flows_fw, flows_bw, network, g1b, g2b, config: TrainConfig, use_bf16: bool
) -> _StepResult:
    """``result`` plus ``mimic.weight`` x the multi-scale EPE of both directions' flows to
    the frozen ``network``'s flows of the same pair (:mod:`flowcore.train.mimic`)."""
    from flowcore.train.mimic import mimic_epe

    with torch.no_grad(), torch.autocast(g1b.device.type, dtype=torch.bfloat16, enabled=use_bf16):
        net_fw, net_bw = network.forward_pair(g1b, g2b)
    net_fw = [f.float() for f in net_fw]
    net_bw = [f.float() for f in net_bw]
    pyramid, hw = config.loss.pyramid_weights, tuple(g1b.shape[-2:])
    loss_fw, epe_fw = mimic_epe(flows_fw, net_fw, pyramid, hw)
    loss_bw, epe_bw = mimic_epe(flows_bw, net_bw, pyramid, hw)
    loss = (loss_fw + loss_bw) / 2
    terms = {
        **result.terms,
        "mimic": loss.detach(),
        "mimic_epe_cells": ((epe_fw[0] + epe_bw[0]) / 2).detach(),
    }
    return _StepResult(result.total + config.mimic.weight * loss, terms)


def init_state(path: str, model_config) -> dict:
    """The weights a run starts from: checkpoint ``path`` (or a shipped network's name) for
    ``model_config``. A checkpoint whose network is wider, in its correlation window or
    its channels, is cut down to it (:func:`flowcore.model.surgery.narrow_correlation`,
    :func:`flowcore.model.surgery.narrow_width`: a narrower student's start). One whose
    correlation window is narrower is widened with zero weights on the added displacements
    (:func:`flowcore.model.surgery.widen_correlation`: the same flow, so the recipes of
    the +-20 network still start from the shipped +-4 one). Any other difference raises
    CheckpointError naming it."""
    import dataclasses

    from flowcore.model.surgery import narrow_correlation, narrow_width, widen_correlation

    init = load_checkpoint(_checkpoint_path(path))
    state, config = init.model_state, init.model_config
    changes: list[str] = []  # said once the start fits, not before a refusal
    try:
        # (field, its cut, its widening: None where the added weights would not exist)
        for name, cut, widen in (
            ("max_displacement", narrow_correlation, widen_correlation),
            ("width_mult", narrow_width, None),
        ):
            have, want = getattr(config, name), getattr(model_config, name)
            if have == want or (want > have and widen is None):
                continue  # a start that cannot be made to fit is refused below
            other = dataclasses.replace(config, **{name: want})
            state = (cut if want < have else widen)(state, config, other)
            verb = "cut" if want < have else "widened"
            changes.append(f"flowviz train: {init.path}: {name} {verb} from {have} to {want}")
            config = other
    except ValueError:
        config = None
    except (RuntimeError, IndexError) as exc:  # a crafted file: weights unlike its config
        from flowcore.train.checkpoint import CheckpointError

        raise CheckpointError(
            f"{init.path}: weights do not fit its own network: {str(exc).splitlines()[0]}"[:300]
        ) from None
    if config != model_config:
        load_checkpoint(init.path, expect_model=model_config)  # raises, naming the difference
    for line in changes:
        print(line, file=sys.stderr)
    return state


def _checkpoint_path(path: str):
    """A checkpoint path, or a shipped network's name ("default", "width05":
    :data:`flowcore.train.default.SHIPPED_NETWORKS`)."""
    from flowcore.train.default import named_checkpoint_path

    return named_checkpoint_path(path)


def _with_distill(result, flows_fw, teacher, dbatch, g1b, occ1, sigma, config, dev) -> _StepResult:
    """The paper's objective plus ``distill.weight`` x the multi-scale EPE to the
    transform-consistency target (:mod:`flowcore.train.distill`)."""
    from flowcore.losses.proxy import proxy_epe
    from flowcore.model.flownetc import upsample_flow

    with torch.no_grad():
        g2rb = blur_layers(dbatch.g2_ref.to(dev), sigma)
        f_teacher = upsample_flow(teacher(g1b, g2rb)[0].float(), g1b.shape[-2:])
        target, moved = distill_target(f_teacher, dbatch.transform.to(dev), dbatch.patches)
        residual = teacher_residual(g1b, g2rb, f_teacher)
        weight = distill_weight(
            target, moved, occ1, dbatch.covered.to(dev), residual, config.distill.residual_max
        )
    loss, epes = proxy_epe(flows_fw, target, weight, config.loss.pyramid_weights, blocks="weighted")
    occupied = occ1.sum().clamp_min(1.0)
    terms = {
        **result.terms,
        "distill": loss.detach(),
        "distill_epe_cells": epes[0].detach(),
        "distill_kept": (weight.sum() / occupied).detach(),
    }
    return _StepResult(result.total + config.distill.weight * loss, terms)


def _use_bf16(setting: str, dev: torch.device) -> bool:
    """``run.bf16`` -> whether this run's network passes use bf16 autocast."""
    if setting == "off":
        return False
    if setting == "on":
        return True
    from flowcore.model.precision import cpu_has_fast_bf16

    return dev.type == "cpu" and cpu_has_fast_bf16()


def _with_teacher(result, flows_fw, targets, config: TrainConfig, spec: GridSpec) -> _StepResult:
    """The paper's objective plus ``teacher.weight`` x the multi-scale EPE to the label-free
    teacher's flow, weighted by its confidence, the label's movers ``teacher.mover_weight``
    times (:class:`TeacherTrainConfig`); ``spec``: the training window's geometry."""
    from flowcore.losses.proxy import proxy_epe
    from flowcore.teacher.weights import mover_weighted_confidence

    target, confidence = targets
    weight = mover_weighted_confidence(
        target,
        confidence,
        spec,
        mover_weight=config.teacher.mover_weight,
        mover_cells=config.teacher.mover_cells,
    )
    loss, epes = proxy_epe(flows_fw, target, weight, config.loss.pyramid_weights, blocks="weighted")
    terms = {
        **result.terms,
        "teacher": loss.detach(),
        "teacher_epe_cells": epes[0].detach(),
        "teacher_confidence_mean": confidence.mean().detach(),
    }
    return _StepResult(result.total + config.teacher.weight * loss, terms)


def _proxy_result(flows_fw, flows_bw, targets, config: TrainConfig) -> _StepResult:
    """The proxy warm start's loss (:class:`flowcore.train.config.ProxyConfig`): both
    directions' multi-scale EPE in cells (:func:`flowcore.losses.proxy.proxy_epe`)."""
    from flowcore.losses.proxy import proxy_epe

    fw_t, bw_t, w_fw, w_bw = targets
    pyramid = config.loss.pyramid_weights
    loss_fw, epe_fw = proxy_epe(flows_fw, fw_t, w_fw, pyramid, blocks="weighted")
    loss_bw, epe_bw = proxy_epe(flows_bw, bw_t, w_bw, pyramid, blocks="weighted")
    terms = {
        "proxy": (loss_fw + loss_bw).detach(),
        "proxy_epe_cells": ((epe_fw[0] + epe_bw[0]) / 2).detach(),
        "proxy_weight_mean": w_fw.mean().detach(),
    }
    return _StepResult(loss_fw + loss_bw, terms)


def truncate_log(path: Path, *, keep_below: int) -> None:
    """On resume, drop log lines of steps that will be run again (a kill may leave extras)."""
    if not path.exists():
        return
    kept = []
    for line in path.read_text().splitlines():
        try:
            if json.loads(line)["step"] <= keep_below:
                kept.append(line)
        except (ValueError, KeyError):
            continue  # a line cut by a kill
    atomic_write_text(path, "".join(k + "\n" for k in kept))


def _all_finite(loss: torch.Tensor, info: DistInfo) -> bool:
    """Whether the loss is finite on every rank (all ranks must skip a step together)."""
    ok = torch.isfinite(loss.detach()).to(torch.float32).reshape(1)
    if info.enabled:
        import torch.distributed as dist

        dist.all_reduce(ok, op=dist.ReduceOp.MIN)
    return bool(ok.item() > 0)


def parameter_sha256(model: torch.nn.Module) -> str:
    """Hash of every parameter's bytes (identical weights <=> identical hash)."""
    import hashlib

    h = hashlib.sha256()
    for p in model.parameters():
        h.update(p.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()
