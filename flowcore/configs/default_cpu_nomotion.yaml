# default_cpu's step-2525 network finetuned (measured; its step 1000 was shipped for a few hours
# on 2026-12-13, docs/results.md) with the motion-consistency term switched off (w_motion 0), everything else as
# default_cpu except the learning rate.
#   flowviz train --config default_cpu --out runs/default --stop-after 2525   # stage 1
#   flowviz train --config default_cpu_nomotion --out runs/nomotion             # stage 2
#   python -m flowcore.train.default runs/nomotion step_001000.pt               # to ship it
# Why (docs/results.md): with the motion term, the agents' flow stayed at the ego's: box
# IoU 63.1 %, what the true ego motion alone gives (63.3 %), and continuing default_cpu
# itself to step 3700 gave 61.6 %. Without the term the data term moves the agents: IoU
# 63.1 -> 73.6 % and moving-cell EPE 0.81 -> 0.44 m in 500 steps, at the same ATE.
name: default_cpu_nomotion
model: {in_channels: 5, width_mult: 0.5, reduced_field: true, half_res: false}
loss: {w_data: 1.0, w_motion: 0.0, w_spatial: 0.003, w_mask_reg: 1.0, use_occlusion: false, use_motion: true, use_spatial: true}
grid: {extent_m: 60.0, cell_m: 0.15}
data: {twin_sequences: ["00", "01", "02", "03", "04", "05", "06", "07"], frames_per_sequence: 150, seed: 0, crop_cells: 128}
blur: {enabled: true, sigma_start_cells: 2.0, sigma_end_cells: 2.0}
augment: {enabled: false, rotation_deg: 10.0, translation_m: 3.5}
schedule: {batch_size: 4, lr: 2.0e-04, lr_constant_epochs: 52, lr_halve_every_epochs: 10, epochs: 52, max_steps: 2500, weight_decay: 0.0}
run: {seed: 0, log_every: 1, checkpoint_every: 25, num_threads: 1, keep_every: 250, init_checkpoint: runs/default/checkpoint.pt}
