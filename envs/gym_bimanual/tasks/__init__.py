"""The four gym_bimanual tasks, one module each."""
