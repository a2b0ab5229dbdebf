"""What Tables II and III compare: the paper's own numbers, the methods we run, and their
readable names.  Shared by the tables (:mod:`deform_lab.paper_tables`) and the findings their
discussion quotes (:mod:`deform_lab.paper_findings`).
"""

from __future__ import annotations

__all__ = ["SHAPES", "PAPER_TABLE2", "PAPER_TABLE3", "TRANSITION_POLICIES", "TABLE3_POLICIES", "TABLE2_LABELS", "TABLE2_SHOWN", "TABLE3_LABELS"]

#: the N = 4 library shapes of Table II, in the paper's names
SHAPES = {"P1": "line", "P2": "triangle", "P3": "square", "P4": "column"}

#: the paper's Table II, seconds
PAPER_TABLE2 = {
    "Quan's [5]": {"P1->P2": 39.0, "P2->P3": 47.1, "P3->P4": 52.7},
    "Park's [9]": {"P1->P2": 72.6, "P2->P3": 59.9, "P3->P4": 70.2},
    "DEFORM (paper)": {"P1->P2": 12.5, "P2->P3": 12.6, "P3->P4": 14.6},
}

#: the paper's Table III: SR %, time s, e_dist, e_sim
PAPER_TABLE3 = {
    "corridor": {"Park's [9]": (80, 121.17, 2.65, 0.25), "Quan's [5]": (95, 82.54, None, 0.26), "DEFORM (paper)": (100, 77.28, 1.9, 0.11)},
    "obstacle_rich": {"Park's [9]": (75, 250.28, 2.51, 0.23), "Quan's [5]": (95, 142.32, None, 0.22), "DEFORM (paper)": (100, 142.16, 1.72, 0.079)},
}


#: the policies of the convergence experiments (registry keys; each is made with
#: ``target_formation=``).  With a commanded shape, ``convex-region``, ``deform-no-reconfig`` and
#: ``deform-no-refine`` are the expert by construction (what they change acts only while
#: navigating); they are run anyway, and their rows must equal the expert's.
TRANSITION_POLICIES: tuple[str, ...] = (
    "deform", "deform-released", "deform-no-reconfig", "deform-no-assign", "deform-no-refine", "park", "quan", "convex-region", "orca",
)

#: the policies of Table III (registry keys), in the table's order
TABLE3_POLICIES: tuple[str, ...] = (
    "deform", "deform-released", "deform-no-reconfig", "deform-no-assign", "deform-no-refine",
    "park", "quan", "convex-region", "orca", "path-follower",
)

#: Table II's readable method names (registry key -> label); a key not here is shown as itself
TABLE2_LABELS: dict[str, str] = {
    "deform": "DEFORM, paper profile",
    "deform-released": "DEFORM, released-code profile",
    "deform-no-reconfig": "DEFORM without reconfiguration (ablation)",
    "deform-no-assign": "DEFORM without task assignment (ablation)",
    "deform-no-refine": "DEFORM without goal refinement (ablation)",
    "park": "Park-style (PSO, fixed slots)",
    "quan": "Quan-style (L-BFGS, Laplacian similarity)",
    "convex-region": "convex-region templates (Alonso-Mora-style)",
    "orca": "Virtual structure + ORCA",
}

#: the methods of ``docs/results/table2.md``, in its order: with a commanded shape the others of
#: :data:`TRANSITION_POLICIES` are the expert by construction (the rendered note checks it)
TABLE2_SHOWN: tuple[str, ...] = ("deform", "deform-released", "deform-no-assign", "park", "quan", "orca")

#: Table III's readable method names (registry key -> label); a key not here is shown as itself
TABLE3_LABELS: dict[str, str] = {
    "deform": "DEFORM, paper profile",
    "deform-released": "DEFORM, released-code profile",
    "deform-no-reconfig": "DEFORM without reconfiguration",
    "deform-no-assign": "DEFORM without task assignment",
    "deform-no-refine": "DEFORM without goal refinement (Eq. 4)",
    "park": "Park-style (PSO)",
    "quan": "Quan-style (L-BFGS, Laplacian)",
    "convex-region": "convex-region templates (Alonso-Mora-style)",
    "orca": "virtual structure + ORCA",
    "path-follower": "path follower (no formation)",
}
