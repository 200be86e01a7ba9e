"""Evaluation: metrics (EVD, NLL, visitation L1, success rate, modified Hausdorff), a split's
held-out metrics per dataset kind (:func:`deep_irl.eval.split_metrics.evaluate_split`), pose-lattice
path metrics, and closed-loop driving on highway-env (:mod:`deep_irl.eval.driving`)."""
