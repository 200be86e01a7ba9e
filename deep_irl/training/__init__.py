"""Training: the Hydra app (train.py), problems and batches, checkpoints, TensorBoard, baselines."""
