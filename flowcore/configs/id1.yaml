# Table I, configuration id1 of the paper: blur=false, motion+spatial=false, reduced field=false, half res=false.
# The paper's full-size network, grid (60 m, 0.15 m cells) and schedule (batch 4, lr 1e-5 for
# 21 epochs then halved every 10, 52 epochs); on CPU pass --steps N for a step budget.
name: id1
model: {in_channels: 5, width_mult: 1.0, reduced_field: false, half_res: false}
loss: {w_data: 1.0, w_motion: 0.003, w_spatial: 0.009, w_mask_reg: 1.0, use_occlusion: false, use_motion: false, use_spatial: true}
grid: {extent_m: 60.0, cell_m: 0.15}
data: {twin_sequences: ["00", "01", "02", "03", "04", "05", "06", "07"], frames_per_sequence: 1000, seed: 0}
blur: {enabled: false, sigma_start_cells: 2.0, sigma_end_cells: 0.5}
augment: {enabled: true, rotation_deg: 10.0, translation_m: 3.5}
schedule: {batch_size: 4, lr: 1.0e-05, lr_constant_epochs: 21, lr_halve_every_epochs: 10, epochs: 52}
run: {seed: 0, log_every: 1, checkpoint_every: 100}
