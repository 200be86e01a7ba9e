enabled: true         # events under <run dir>/tb (rank 0 only)
