# t8 of docs/campaign.md: t7 (default_cpu_teacher_160_movers) with the teacher's movers
# registered on their own (teacher.labels.mover_flow: search, flowcore/teacher/register.py):
# each moving cluster, grown by 3 cells and by the small tall object it lies on, gets the
# one translation that best explains its heights in the other grid, instead of DIS's flow.
# Chosen on twin 08 (every 10th pair of 0-200, the teacher as a flow): box IoU 72.5 -> 77.9 %,
# moving-cell EPE 0.41 -> 0.22 m (DIS: 81.0 %, 0.26 m), confident labels off by > 1 cell
# 1.5 -> 1.9 %. Clusters of 4 cells gave 78.8 % on the twin but 8-17 movers per pair on the
# slow real KITTI scans of ../shared/data (against 2-7 with 8 cells): kept at 8.
# Started from the network shipped then (the t7 average); now from width05 (t8 mean at +-4).
#   flowviz train --config default_cpu_teacher_160_search --out runs/t8
name: default_cpu_teacher_160_search
model: {in_channels: 5, width_mult: 0.5, reduced_field: true, half_res: false}
loss: {w_data: 1.0, w_motion: 0.0, w_spatial: 0.003, w_mask_reg: 1.0, use_occlusion: false, use_motion: true, use_spatial: true}
grid: {extent_m: 60.0, cell_m: 0.15}
data: {twin_sequences: ["00", "01", "02", "03", "04", "05", "06", "07"], frames_per_sequence: 150, seed: 0, crop_cells: 160, precompute_samples_per_pair: 2}
blur: {enabled: true, sigma_start_cells: 2.0, sigma_end_cells: 2.0}
augment: {enabled: true, rotation_deg: 10.0, translation_m: 3.5, relative_rotation_deg: 2.0, relative_shift_cells: 6}
schedule: {batch_size: 4, lr: 1.0e-04, lr_constant_epochs: 52, lr_halve_every_epochs: 10, epochs: 52, max_steps: 6000, weight_decay: 0.0}
teacher: {enabled: true, weight: 1.0, margin_cells: 32, max_motion_disagreement_m: 0.25, mover_weight: 5.0, labels: {mover_flow: search, claim_objects: true, grow_cells: 3}}
run: {seed: 3, log_every: 1, checkpoint_every: 25, num_threads: 1, keep_every: 100, init_checkpoint: width05, bf16: auto}
