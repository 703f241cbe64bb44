# Fits a handful of samples in minutes on 2 CPU cores: the sanity check that a method
# can learn at all (tests/train/test_overfit.py, docs/make_blender_figure.py).
# Train with --max-steps (700 for DDF-HO, 300 for the SDF baseline with model.kind: sdf).
name: overfit8
model:
  kind: ddf
  encoder: resnet18
  pyramid_levels: 3
  feature_dim: 32
  mlp_width: 128
  pe_freqs_origin: 6
  pe_freqs_dir: 3
  rfa_points: 4
data:
  image_size: 64
  rays_per_object: 2048
  sym_pairs_per_object: 128
  crop_jitter: 0.0
  color_jitter: 0.0
train:
  batch_size: 8
  lr: 1.0e-3
  epochs: 100000
  checkpoint_every: 100
  validate_every: 100000
  val_samples: 0
  num_workers: 0
  amp: false
