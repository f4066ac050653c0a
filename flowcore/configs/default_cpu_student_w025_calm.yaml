# s3 of docs/campaign.md (issue 16/19): s2 continued at a quarter of its learning rate.
# s2's snapshots 500 steps apart swung 0.4-12 % in their own fit's translation scale and
# 6-10 % in twin 08's ARE at lr 2e-4; this run starts from s2's last weights (step 6271,
# campaign/s2_latest.pt, float16) with lr 5e-5, all else as s2 (the same seed, so it
# reads s2's sample store), so that its snapshots are calm enough to be averaged and
# judged on twin 08.
#   flowviz train --config default_cpu_student_w025_calm --out runs/s3
name: default_cpu_student_w025_calm
model: {in_channels: 5, width_mult: 0.25, reduced_field: true, half_res: false, max_displacement: 4}
loss: {w_data: 1.0, w_motion: 0.0, w_spatial: 0.003, w_mask_reg: 1.0, use_occlusion: false, use_motion: true, use_spatial: true}
grid: {extent_m: 60.0, cell_m: 0.15}
data: {twin_sequences: ["00", "01", "02", "03", "04", "05", "06", "07"], frames_per_sequence: 150, seed: 0, crop_cells: 160, precompute_samples_per_pair: 2}
blur: {enabled: true, sigma_start_cells: 2.0, sigma_end_cells: 2.0}
augment: {enabled: true, rotation_deg: 10.0, translation_m: 3.5, relative_rotation_deg: 2.0, relative_shift_cells: 6}
schedule: {batch_size: 4, lr: 5.0e-05, lr_constant_epochs: 52, lr_halve_every_epochs: 10, epochs: 52, max_steps: 12000, weight_decay: 0.0}
teacher: {enabled: true, weight: 1.0, margin_cells: 32, max_motion_disagreement_m: 0.25, mover_weight: 5.0, labels: {mover_flow: search, claim_objects: true, grow_cells: 3}}
mimic: {network: width05, weight: 1.0}
run: {seed: 3, log_every: 1, checkpoint_every: 25, num_threads: 1, keep_every: 100, init_checkpoint: campaign/s2_latest.pt, bf16: auto}
