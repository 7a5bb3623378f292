"""The study at the paper's budget across GPU leases: the plan of runs (:mod:`.plan`), the
committed checkpoint store (:mod:`.store`, its file format :mod:`.packing`) with the runs'
snapshots (:mod:`.snapshots`), and where the study stands (:mod:`.status`).

    python -m lease.budget status [--fraction S]   # here: done / reached / next, GPU time left
    python -m lease.budget restore                 # device: checkpoints/ -> runs/
    python -m lease.budget commands [--fraction S] # device: the train.py command of each unit left
    python -m lease.budget save --out DIR          # device: runs/ -> DIR (the store, done runs)
    python -m lease.budget unpack DIR              # here: DIR -> checkpoints/, policies/, results/
    python -m lease.budget clusters large small    # the highest-force cluster of each size
    python -m lease.budget methods                 # NAME=policies/PATH of each Table IV method
    python -m lease.budget table-iv --plan NAME    # an extra plan's Table IV command (--files: its inputs)

``--plan NAME`` (status, restore, commands, save, unpack): ``study`` (default), ``regime:<NAME>``,
``seed:<N>`` or ``student``, the extra plans of :mod:`.plans`.

docs/BUDGET.md tells how a lease is spent.
"""
