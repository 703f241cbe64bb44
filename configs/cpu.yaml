# A smaller DDF-HO that trains meaningfully on 2 CPU cores in an hour or two
# (ResNet18, 4 pyramid levels, 128x128 crops, 4K rays per object): 3.48M parameters
# (the SDF baseline with model.kind: sdf, 3.38M).
name: cpu
model:
  kind: ddf
  encoder: resnet18
  pyramid_levels: 4
  feature_dim: 128
  mlp_width: 256
  pe_freqs_origin: 8
  pe_freqs_dir: 4
data:
  image_size: 128
  rays_per_object: 4096
  sym_pairs_per_object: 512
train:
  batch_size: 8
  lr: 3.0e-4
  epochs: 30
  checkpoint_every: 200
  validate_every: 200
  val_samples: 32
  num_workers: 1
  amp: false
