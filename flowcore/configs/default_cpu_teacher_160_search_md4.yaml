# t9 of docs/campaign.md: t8 (default_cpu_teacher_160_search) with the correlation window
# narrowed from +-20 to +-4 conv3 cells (25 displacement channels instead of 441; one conv3
# cell is 8 grid cells, 1.2 m): the head of the network costs 40 % less (issue 19).
# The shipped network narrowed without training (flowcore/model/surgery.py) already scores
# like the wide one on twin 08 (docs/model.md, "A narrower correlation window"); this run
# continues the t8 recipe on it. A wide init checkpoint is narrowed when loaded.
#   flowviz train --config default_cpu_teacher_160_search_md4 --out runs/t9
name: default_cpu_teacher_160_search_md4
model: {in_channels: 5, width_mult: 0.5, reduced_field: true, half_res: false, max_displacement: 4}
loss: {w_data: 1.0, w_motion: 0.0, w_spatial: 0.003, w_mask_reg: 1.0, use_occlusion: false, use_motion: true, use_spatial: true}
grid: {extent_m: 60.0, cell_m: 0.15}
data: {twin_sequences: ["00", "01", "02", "03", "04", "05", "06", "07"], frames_per_sequence: 150, seed: 0, crop_cells: 160, precompute_samples_per_pair: 2}
blur: {enabled: true, sigma_start_cells: 2.0, sigma_end_cells: 2.0}
augment: {enabled: true, rotation_deg: 10.0, translation_m: 3.5, relative_rotation_deg: 2.0, relative_shift_cells: 6}
schedule: {batch_size: 4, lr: 5.0e-05, lr_constant_epochs: 52, lr_halve_every_epochs: 10, epochs: 52, max_steps: 6000, weight_decay: 0.0}
teacher: {enabled: true, weight: 1.0, margin_cells: 32, max_motion_disagreement_m: 0.25, mover_weight: 5.0, labels: {mover_flow: search, claim_objects: true, grow_cells: 3}}
run: {seed: 3, log_every: 1, checkpoint_every: 25, num_threads: 1, keep_every: 100, init_checkpoint: width05, bf16: auto}
