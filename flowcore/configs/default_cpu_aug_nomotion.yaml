# default_cpu_aug's step-4000 network (which follows motion across the rows) finetuned
# with the motion-consistency term switched off (w_motion 0), as default_cpu_nomotion does
# for default_cpu (docs/results.md), everything else as default_cpu_aug except the lr.
#   flowviz train --config default_cpu_aug --out runs/default_aug --steps 4000   # stage 1
#   flowviz train --config default_cpu_aug_nomotion --out runs/aug_nomotion       # stage 2
name: default_cpu_aug_nomotion
model: {in_channels: 5, width_mult: 0.5, reduced_field: true, half_res: false}
loss: {w_data: 1.0, w_motion: 0.0, w_spatial: 0.003, w_mask_reg: 1.0, use_occlusion: false, use_motion: true, use_spatial: true}
grid: {extent_m: 60.0, cell_m: 0.15}
data: {twin_sequences: ["00", "01", "02", "03", "04", "05", "06", "07"], frames_per_sequence: 150, seed: 0, crop_cells: 128}
blur: {enabled: true, sigma_start_cells: 2.0, sigma_end_cells: 2.0}
augment: {enabled: true, rotation_deg: 10.0, translation_m: 3.5, relative_rotation_deg: 2.0, relative_shift_cells: 6}
schedule: {batch_size: 4, lr: 2.0e-04, lr_constant_epochs: 52, lr_halve_every_epochs: 10, epochs: 52, max_steps: 1000, weight_decay: 0.0}
run: {seed: 1, log_every: 1, checkpoint_every: 25, num_threads: 1, keep_every: 250, init_checkpoint: runs/default_aug/step_004000.pt}
