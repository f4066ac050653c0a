"""Camera training behind ``flowviz train --config camera.yaml`` (paper Sec. IV-B), on CPU.

Four stages (:class:`flowcore.camera.train_config.CameraScheduleConfig`):

0. ``proxy``: the frontend regresses DIS's consistent flow (the stand-in for UnFlow's
   pretrained weights, :mod:`flowcore.camera.train_config`): per pyramid level and
   direction the mean end-point error, in that level's pixels, between the level's flow
   and the proxy area-down-sampled to it, over the pixels whose proxy weight is 1 there,
   levels weighted as the census term (``loss.pyramid_weights``); Adam at ``lr_proxy``;
1. ``frontend``: FlowNetC on RGB windows with UnFlow's objective
   (:func:`flowcore.camera.frontend.camera_frontend_loss`), Adam at ``lr_frontend``;
2. ``backend``: the frontend frozen; per direction the reference mask of its flow (8-point
   F by :func:`flowcore.camera.fundamental.fit_fundamental` on the pixels whose flow
   stays in the window, m_ref = 1 - tanh((e / 1 px)^2)), the backend's five parameters
   and motion mask from (image 1, image 2, m_ref, flow), and the loss
   L = mean(m rho(e_motion^2)) + w_mask_reg mean(rho((m_ref - m)^2)) over those pixels
   (:func:`flowcore.camera.motion.motion_consistency_loss`), Adam at ``lr_backend``;
3. ``joint``: both, the frontend objective plus its motion term against the backend's F
   and masks of both directions (``loss.w_motion``), frontend at ``lr_joint``.

A pair whose flow gives no fundamental matrix (a window of sky) takes m_ref = 1 (Zhou et
al.'s target). The backend sees the flow detached (the motion term carries the gradient
to the frontend in stage 3). Reproducibility as :mod:`flowcore.train.loop`: the batch of
step s depends on (seed, s) only, and both Adam states are in the checkpoint, so a run
resumed after a kill continues where it stopped.

Outputs in RUN_DIR: ``config.yaml``, ``train_log.jsonl`` (``step``, ``stage``, ``loss``,
every term), ``checkpoint.pt`` (latest, resumable), ``step_NNNNNN.pt`` every
``run.keep_every``, ``final.pt`` (:func:`flowcore.camera.network.save_camera_checkpoint`).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from flowcore.camera.backend import MotionBackend
from flowcore.camera.frontend import CameraMotionInputs, build_camera_frontend, camera_frontend_loss
from flowcore.camera.fundamental import fit_fundamental, reference_mask
from flowcore.camera.motion import motion_consistency_loss
from flowcore.camera.network import frontend_input, load_camera_checkpoint, save_camera_checkpoint
from flowcore.camera.train_config import CameraTrainConfig, save_camera_train_config
from flowcore.camera.train_data import CameraPairSource
from flowcore.errors import DegenerateInputError, FlowvizError
from flowcore.losses.objective import upsample_flow
from flowcore.losses.proxy import proxy_epe
from flowcore.losses.warp import border_mask
from flowcore.train.loop import FINAL, LATEST, LOG, parameter_sha256, truncate_log


@dataclass(frozen=True)
class CameraTrainSummary:
    out_dir: Path
    steps_done: int
    total_steps: int
    final_checkpoint: Path | None
    last_terms: dict[str, float]
    frontend_sha256: str
    backend_sha256: str


def reference_masks(flow: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """(B, 1, H, W) m_ref of each sample's flow (B, 2, H, W) px over ``valid`` (B, 1, H, W)
    pixels (module docstring, stage 2); 1 where no fundamental matrix fits."""
    out = torch.ones(flow.shape[0], 1, *flow.shape[-2:])
    f = flow.detach().cpu().numpy()
    v = valid.detach().cpu().numpy()[:, 0] > 0
    for b in range(flow.shape[0]):
        try:
            fit = fit_fundamental(f[b], v[b], max_points=2000, seed=b)
        except DegenerateInputError:
            continue
        out[b, 0] = torch.from_numpy(reference_mask(fit.error_px).astype(np.float32))
    return out.to(flow.device)


def _backend_pass(backend, img_a, img_b, flow_ab, K):
    """Backend on one direction: (F (B, 3, 3), motion mask, m_ref, valid)."""
    valid = border_mask(flow_ab)
    ref = reference_masks(flow_ab, valid)
    out = backend(img_a, img_b, ref, flow_ab.detach())
    return out.fundamental(K), out.motion_mask, ref, valid, out


def train_camera(
    config: CameraTrainConfig,
    out_dir: str | Path,
    *,
    steps: int | None = None,
    resume: bool = False,
    progress: bool = True,
    source: CameraPairSource | None = None,
    stop_after: int | None = None,
) -> CameraTrainSummary:
    """Train per ``config`` into ``out_dir`` (module docstring). ``steps`` overrides the
    schedule's total (the stages keep their lengths; steps past them are ``joint``);
    ``stop_after`` ends this invocation after that many steps, checkpointed."""
    out_dir = Path(out_dir)
    sched = config.schedule
    total = sched.total_steps if steps is None else int(steps)
    if total < 1:
        raise FlowvizError(f"--steps must be >= 1, got {total}")
    if config.run.num_threads > 0:
        torch.set_num_threads(config.run.num_threads)
    torch.manual_seed(config.run.seed)
    frontend = build_camera_frontend(config.model)
    backend = MotionBackend(config.backend)
    opt_f = torch.optim.Adam(frontend.parameters(), lr=sched.lr_frontend, betas=sched.betas)
    opt_b = torch.optim.Adam(backend.parameters(), lr=sched.lr_backend, betas=sched.betas)
    start = 0
    ckpt_path = out_dir / LATEST
    if resume and ckpt_path.is_file():
        net, ckpt = load_camera_checkpoint(ckpt_path)
        if ckpt.model_config != config.model or net.backend.config != config.backend:
            raise FlowvizError(f"{ckpt_path}: made for another model than {out_dir}/config.yaml")
        frontend.load_state_dict(net.frontend.state_dict())
        backend.load_state_dict(net.backend.state_dict())
        from flowcore.train.resume import resume_state

        start = resume_state(ckpt, {"optimizer": opt_f, "optimizer_backend": opt_b})
    elif config.run.init_checkpoint is not None:
        net, _ = load_camera_checkpoint(config.run.init_checkpoint)
        frontend.load_state_dict(net.frontend.state_dict())
        backend.load_state_dict(net.backend.state_dict())
    elif resume:
        print(f"flowviz train: no checkpoint in {out_dir}, starting from step 0", file=sys.stderr)

    out_dir.mkdir(parents=True, exist_ok=True)
    save_camera_train_config(config, out_dir / "config.yaml")
    truncate_log(out_dir / LOG, keep_below=start)
    source = source or CameraPairSource(config.data, progress=progress)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, initial=start, desc=f"train {config.name}", unit="step")
    meta = {"name": config.name, "crop_hw": list(config.data.crop_hw)}
    end = total if stop_after is None else min(total, start + stop_after)
    last_terms: dict[str, float] = {}
    skipped = 0
    for step in range(start, end):
        t0 = time.perf_counter()
        stage = sched.stage_at(step)
        img1, img2, K = source.batch(step, batch_size=sched.batch_size, seed=config.run.seed)
        if stage == "proxy":
            targets = source.proxy_batch(step, batch_size=sched.batch_size, seed=config.run.seed)
            loss, terms = _proxy_loss(config, frontend, img1, img2, targets)
        else:
            loss, terms = _stage_loss(stage, config, frontend, backend, img1, img2, K)
        opt_f.zero_grad(set_to_none=True)
        opt_b.zero_grad(set_to_none=True)
        if torch.isfinite(loss):
            loss.backward()
        if not torch.isfinite(loss) or not _finite_grads(frontend, backend):
            skipped += 1  # a non-finite loss or gradient never reaches the weights
            if skipped > 10:
                raise FlowvizError(
                    f"training diverged: non-finite loss or gradients at {skipped} steps "
                    f"(last step {step}, {stage})"
                )
            continue
        if stage != "backend":
            for g in opt_f.param_groups:
                g["lr"] = {"proxy": sched.lr_proxy, "frontend": sched.lr_frontend}.get(
                    stage, sched.lr_joint
                )
            torch.nn.utils.clip_grad_norm_(frontend.parameters(), sched.grad_clip_norm)
            opt_f.step()
        if stage in ("backend", "joint"):
            torch.nn.utils.clip_grad_norm_(backend.parameters(), sched.grad_clip_norm)
            opt_b.step()
        last_terms = terms
        done = step + 1
        if done % config.run.log_every == 0 or done == total:
            rec = {"step": done, "stage": stage, "loss": float(loss.detach()), **terms}
            rec["step_s"] = round(time.perf_counter() - t0, 4)
            with open(out_dir / LOG, "a") as f:
                f.write(json.dumps(rec) + "\n")

        def save(path, done=done, **extra):
            save_camera_checkpoint(
                path, frontend, config.model, backend, step=done, **meta, **extra
            )

        if done % config.run.checkpoint_every == 0 or done in (total, end):
            save(ckpt_path, optimizer=opt_f.state_dict(), optimizer_backend=opt_b.state_dict())
        if config.run.keep_every is not None and done % config.run.keep_every == 0:
            save(out_dir / f"step_{done:06d}.pt")
        if bar is not None:
            bar.update(1)
            bar.set_postfix(stage=stage, loss=f"{float(loss.detach()):.3f}")
    final = None
    if end == total:
        final = out_dir / FINAL
        save_camera_checkpoint(final, frontend, config.model, backend, step=total, **meta)
    if bar is not None:
        bar.close()
    return CameraTrainSummary(
        out_dir,
        end - start,
        total,
        final,
        last_terms,
        parameter_sha256(frontend),
        parameter_sha256(backend),
    )


def _finite_grads(*modules: torch.nn.Module) -> bool:
    return all(
        p.grad is None or bool(torch.isfinite(p.grad).all())
        for m in modules
        for p in m.parameters()
    )


def _proxy_loss(config, frontend, img1, img2, targets):
    """Stage 0 (module docstring): (loss, {term: float})."""
    fw_t, bw_t, w_fw, w_bw = targets
    frontend.train()
    x1, x2 = frontend_input(img1), frontend_input(img2)
    pyramid = config.loss.pyramid_weights
    loss_fw, epe_fw = proxy_epe(frontend(x1, x2), fw_t, w_fw, pyramid)
    loss_bw, epe_bw = proxy_epe(frontend(x2, x1), bw_t, w_bw, pyramid)
    with torch.no_grad():
        terms = {
            "proxy": float(loss_fw + loss_bw),
            "proxy_epe_px": float(epe_fw[0] + epe_bw[0]) / 2,
            "proxy_epe_coarse_px": float(epe_fw[-1] + epe_bw[-1]) / 2,
        }
    terms["proxy_weight_mean"] = float(w_fw.mean())
    return loss_fw + loss_bw, terms


def _stage_loss(stage, config, frontend, backend, img1, img2, K):
    """(loss with gradient, {term: float}) of one batch in ``stage`` (module docstring)."""
    x1, x2 = frontend_input(img1), frontend_input(img2)
    size = tuple(img1.shape[-2:])
    if stage == "backend":
        frontend.eval()
        backend.train()
        with torch.no_grad():
            fw = upsample_flow(frontend(x1, x2)[0], size)
            bw = upsample_flow(frontend(x2, x1)[0], size)
        total = img1.new_zeros(())
        terms: dict[str, float] = {}
        for tag, (a, b, flow) in {"fw": (img1, img2, fw), "bw": (img2, img1, bw)}.items():
            F, m, ref, valid, out = _backend_pass(backend, a, b, flow, K)
            robust, reg = motion_consistency_loss(flow, F, m, m_ref=ref, valid=valid)
            total = total + robust + config.loss.w_mask_reg * reg
            terms[f"motion_{tag}"] = float(robust.detach())
            terms[f"mask_reg_motion_{tag}"] = float(reg.detach())
            terms[f"mask_mean_{tag}"] = float(m.detach().mean())
            terms[f"ref_mean_{tag}"] = float(ref.mean())
        return total, terms
    frontend.train()
    flows_fw, flows_bw = frontend(x1, x2), frontend(x2, x1)
    motion = None
    if stage == "joint":
        backend.train()
        fw = upsample_flow(flows_fw[0], size)
        bw = upsample_flow(flows_bw[0], size)
        F_fw, m_fw, ref_fw, _, _ = _backend_pass(backend, img1, img2, fw.detach(), K)
        F_bw, m_bw, ref_bw, _, _ = _backend_pass(backend, img2, img1, bw.detach(), K)
        motion = CameraMotionInputs(F_fw, F_bw, m_fw, m_bw, ref_fw, ref_bw)
    result = camera_frontend_loss(img1, img2, flows_fw, flows_bw, config.loss, motion=motion)
    terms = {k: float(v) for k, v in result.terms.items()}
    return result.total, terms
