"""Evaluation: metrics (EVD, NLL, visitation L1, success rate, modified Hausdorff) and evaluate()."""
