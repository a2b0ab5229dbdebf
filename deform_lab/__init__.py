"""The experiments layer of deform-env (``deform_lab``): the ``deform`` command, the evaluation
harness, the paper's tables and figures, and the single-learner Gymnasium view.

=============================  =================================================================
module                         what it is
=============================  =================================================================
:mod:`.cli`                    ``deform run | eval | bench | train | scenarios | policies``
:mod:`.evaluation`             policies x scenarios x seeds in worker processes, one row each
:mod:`.paper_tables`           Table II (convergence), Table III (confined worlds), Figs. 6, 8, 9b
:mod:`.doc_blocks`             generated blocks between ``<!-- NAME:begin/end -->`` markers
:mod:`.single_learner`         ``gym.make("deform_env/CorridorSingle-v0")``: one robot learns
                               among expert teammates
=============================  =================================================================

The top of the one-way layers: ``deform_env`` <- ``deform_policies`` <- ``deform_baselines`` <-
``deform_train`` <- ``deform_lab``.
"""
