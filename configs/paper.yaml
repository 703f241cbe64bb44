# DDF-HO as in the paper (ObMan): ResNet34, 5-level pyramid, 20K rays per object,
# Adam lr 1e-4, 100 epochs. 24.46M parameters (the paper reports 24.5M).
name: paper
model:
  kind: ddf
  encoder: resnet34
  pyramid_levels: 5
  feature_dim: 384
  mlp_width: 512
  mlp_depth: 8
  vis_head_layer: 3
  skip_layer: 4
  rfa: true
  rfa_points: 8
  rfa_heads: 2
  rfa_segment: fixed  # the paper's segment P..P + rfa_length theta
  global_hand: true
  ihf: true
  ihf_joints: 8
loss:
  lambda_dist: 5.0
  lambda_sym: 0.5
  symmetry: true
data:
  image_size: 224
  rays_per_object: 20000
  sym_pairs_per_object: 1024
train:
  batch_size: 8
  lr: 1.0e-4
  epochs: 100
  checkpoint_every: 1000
  validate_every: 1000
  val_samples: 64
  num_workers: 4
  amp: true
