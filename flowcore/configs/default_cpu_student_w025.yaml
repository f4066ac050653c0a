# s1/s2 of docs/campaign.md (issue 19): a student at width 0.25 with the +-4 correlation
# window, a quarter of the width-0.5 network's multiply-accumulates (width05: t8's mean at
# +-4, shipped until 2026-12-24). It starts from width05 cut to width 0.25 (each layer's
# strongest channels, flowcore.model.surgery.narrow_width; from scratch it had not moved
# after 550 steps) and trains on the t8 recipe (the label-free teacher's labels and the
# paper's objective) plus width05's own flows, level by level (mimic:
# flowcore/train/mimic.py). The same data, augmentation, teacher and seed as t8/t9, so it
# reads the same sample store. The mean of s2's steps 5000-6200 is the shipped network.
#   flowviz train --config default_cpu_student_w025 --out runs/s2
name: default_cpu_student_w025
model: {in_channels: 5, width_mult: 0.25, reduced_field: true, half_res: false, max_displacement: 4}
loss: {w_data: 1.0, w_motion: 0.0, w_spatial: 0.003, w_mask_reg: 1.0, use_occlusion: false, use_motion: true, use_spatial: true}
grid: {extent_m: 60.0, cell_m: 0.15}
data: {twin_sequences: ["00", "01", "02", "03", "04", "05", "06", "07"], frames_per_sequence: 150, seed: 0, crop_cells: 160, precompute_samples_per_pair: 2}
blur: {enabled: true, sigma_start_cells: 2.0, sigma_end_cells: 2.0}
augment: {enabled: true, rotation_deg: 10.0, translation_m: 3.5, relative_rotation_deg: 2.0, relative_shift_cells: 6}
schedule: {batch_size: 4, lr: 2.0e-04, lr_constant_epochs: 52, lr_halve_every_epochs: 10, epochs: 52, max_steps: 12000, weight_decay: 0.0}
teacher: {enabled: true, weight: 1.0, margin_cells: 32, max_motion_disagreement_m: 0.25, mover_weight: 5.0, labels: {mover_flow: search, claim_objects: true, grow_cells: 3}}
mimic: {network: width05, weight: 1.0}
run: {seed: 3, log_every: 1, checkpoint_every: 25, num_threads: 1, keep_every: 100, init_checkpoint: width05, bf16: auto}
