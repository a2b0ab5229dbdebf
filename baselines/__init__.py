"""The methods DEFORM is compared with (``deform_baselines``, from the ``baselines/`` folder).

=====================  =========================================================================
module                 method
=====================  =========================================================================
:mod:`.park`           Park-style PSO formation control (the expert with a PSO controller stage)
:mod:`.quan`           Quan-style per-robot trajectory optimisation with the Laplacian cost
:mod:`.convex_region`  Alonso-Mora-style template fit in a convex free region (the expert with
                       a convex-region shape stage)
:mod:`.orca`           virtual structure + ORCA
=====================  =========================================================================

Registry keys: ``park``, ``quan``, ``convex-region``, ``orca`` (:mod:`deform_env.registry`).
They build on :mod:`deform_env` and :mod:`deform_policies` only.
"""
