"""The methods DEFORM is compared with (Quan-style, Park-style, ...); they follow the same
``Policy`` protocol as :mod:`policies`.  Added by the baselines issue."""
