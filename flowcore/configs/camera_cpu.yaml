# The shipped camera networks (docs/camera_pipeline.md, "Training"): FlowNetC width 0.5
# with the reduced field and a +-64 px correlation on 128 x 256 windows of the twin's
# image_2 at scale 0.5: first on DIS proxy flow (standing in for UnFlow's pretrained
# weights), then UnFlow's losses, then the motion backend, then both (paper Sec. IV-B).
# flowviz train --config camera_cpu --out runs/camera
modality: camera
name: camera_cpu
model: {in_channels: 3, width_mult: 0.5, reduced_field: true, half_res: false, max_displacement: 8, corr_stride: 2, corr_normalise: true}
backend: {width: 16, use_flow_input: true, flow_scale_px: 20.0}
loss: {w_census: 1.0, w_fb: 0.2, w_smooth: 3.0, w_motion: 1.0, w_mask_reg: 1.0, use_occlusion: false, coarse_at_level_resolution: true}
data: {twin_sequences: ["00", "01", "02", "03", "04", "05", "06", "07"], frames_per_sequence: 100, seed: 0, camera_scale: 0.5, crop_hw: [128, 256]}
schedule: {batch_size: 4, proxy_steps: 1000, frontend_steps: 1400, backend_steps: 400, joint_steps: 200, lr_proxy: 3.0e-4, lr_frontend: 1.0e-4, lr_backend: 1.0e-4, lr_joint: 5.0e-5}
run: {seed: 0, log_every: 1, checkpoint_every: 25, num_threads: 1, keep_every: 200}
