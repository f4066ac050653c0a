# Table I configuration id5 (blur + motion/spatial + reduced field + half output resolution) at the CPU budget of docs/results.md, equal for
# id1-id5: width 0.25, random 128 x 128 windows (19.2 m) of the 60 m grid, batch 4, 400 steps, constant lr 3e-4,
# no weight decay, no augmentation, constant blur sigma 2 cells where blur is on.
name: cpu_id5
model: {in_channels: 5, width_mult: 0.25, reduced_field: true, half_res: true}
loss: {w_data: 1.0, w_motion: 0.003, w_spatial: 0.003, w_mask_reg: 1.0, use_occlusion: false, use_motion: true, use_spatial: true}
grid: {extent_m: 60.0, cell_m: 0.15}
data: {twin_sequences: ["00", "01", "02", "03", "04", "05", "06", "07"], frames_per_sequence: 150, seed: 0, crop_cells: 128}
blur: {enabled: true, sigma_start_cells: 2.0, sigma_end_cells: 2.0}
augment: {enabled: false, rotation_deg: 10.0, translation_m: 3.5}
schedule: {batch_size: 4, lr: 3.0e-04, lr_constant_epochs: 52, lr_halve_every_epochs: 10, epochs: 52, max_steps: 400, weight_decay: 0.0}
run: {seed: 0, log_every: 1, checkpoint_every: 50, num_threads: 1}
