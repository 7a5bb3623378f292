"""GPU-lease tooling, run from the checkout's root and not part of the installed package: the study
across leases (``python -m lease.budget``), Warp's kernel cache carried from one lease to the next
(``python -m lease.kernel_cache``, the part names in :mod:`lease.kcache`), and the working tree
slimmed to fit a call (``python -m lease.device_tree``). docs/BUDGET.md tells how a lease is spent."""
