"""The README's throughput tables and ledger are rendered from the committed runs of
``benchmarks/env_throughput.py --out`` (``docs/results/throughput/*.json``): a hand edit of a
cell, or runs that no longer say what the tables say, fail here."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ROWS = ROOT / "docs" / "results" / "throughput"
BEGIN, END = "<!-- env-throughput:begin -->", "<!-- env-throughput:end -->"


def _n(x: float) -> str:
    return f"{x:,.0f}".replace(",", " ")


def _us(x: float) -> str:
    return f"{x / 1000:.1f} ms" if x >= 1000 else f"{x:.0f} us"


def _x(r: float) -> str:
    """A ratio to two decimals, or three where two would round it up to a whole number (1.997,
    not 2.00: the acceptance lines are whole numbers)."""
    return f"{r:.3f}" if np.floor(round(r, 2)) != np.floor(r) else f"{r:.2f}"


def _fn(name: str) -> str:
    """A profiled function's name: torch's C methods by their own name (``run_backward``)."""
    m = re.search(r"<(?:built-in )?method '?([\w.]+)'?", name)
    return m.group(1) if m else name


def _where(function: str) -> str:
    """A profiled Python function as ``file:name`` (``chipmunk.py:drive``)."""
    m = re.fullmatch(r"(.+?):\d+\((.+)\)", function)
    return f"{m.group(1)}:{m.group(2)}" if m else function


def _torch(p: dict) -> str:
    """torch's threads in a PPO run (one, unless the run says otherwise)."""
    n = p.get("torch_threads", 1)
    if p.get("torch_as_trained"):
        return (f"torch as `deform train ppo` runs it: {n} threads for the copies, the baseline and the vector engines' updates, "
                f"one for the vector engines' rollouts")
    return "torch on one thread" if n == 1 else f"torch on {n} threads (for every engine and the baseline)"


def _runs() -> list[dict]:
    """Every committed run but the experiments (code that was tried and not kept), oldest first."""
    every = sorted((json.loads(p.read_text()) | {"_file": p.name} for p in ROWS.glob("*.json")), key=lambda d: d["provenance"]["date"])
    return [d for d in every if not d["_file"].endswith("_experiment.json")]


def _ppo_variant(d: dict) -> str:
    """The PPO settings a run changed from the benchmark's defaults ('' for none)."""
    flags = ("--ppo-epochs", "--ppo-batch", "--ppo-copies", "--ppo-threads", "--ppo-torch-threads", "--tiny")
    argv, out = d.get("argv", []), []
    for i, a in enumerate(argv):
        key = a.split("=")[0]
        if key in flags:
            out.append(a if "=" in a or key == "--tiny" else f"{a} {argv[i + 1]}")  # --tiny takes no value
    return " ".join(out)


def render() -> str:
    """The tables block, from the newest committed run that has each section."""
    # the tables: runs with nothing started beside them, and not an experiment (a run of code that
    # was tried and not kept: ``*_experiment.json``, cited in the prose only)
    kept = _runs()
    docs = [d for d in kept if not d.get("load")]
    loaded = [d for d in kept if d.get("load")]
    out: list[str] = []
    single = next((d for d in reversed(docs) if "single" in d), None)
    if single:
        s, prov = single["single"], single["provenance"]
        res, peer = s["results"], s["peer"]
        out += [f"Single env, from [`{single['_file']}`](docs/results/throughput/{single['_file']}) (code version `{prov['code_version']}`, {prov['date'][:10]}, "
                f"load average {single['load_average'][0]:.1f} at the start and {single['load_average_end'][0]:.1f} at the end on {single['cpus']} cores; "
                f"steps/s at the median chunk, step time at p95):", "",
                f"| single env (both sensors, metrics on) | steps/s | p95 step | MPE2 `{peer.removeprefix('mpe2_')}`, same N | ratio |", "|---|---|---|---|---|"]
        variants = {"threads2": "threads=2", "kinematic": 'dynamics="kinematic"', "kinematic_threads2": 'dynamics="kinematic", threads=2',
                    "lazy_infos": "lazy_infos=True", "kinematic_lazy_infos": 'dynamics="kinematic", lazy_infos=True',
                    "rotated": 'ray_directions="rotated"', "kinematic_lazy_infos_rotated": 'dynamics="kinematic", lazy_infos=True, ray_directions="rotated"'}
        for key, v in res.items():
            m = re.fullmatch(r"deform_([a-z]+(?:_[a-z]+)*?)_N(\d+)(?:_(" + "|".join(variants) + "))?", key)
            if not m:
                continue
            world, n, tag = m.group(1), int(m.group(2)), m.group(3)
            mpe = res.get(f"{peer}_N{n}")
            extra = ""
            if n == 4 and f"{peer}_N3" in res:
                extra = f" (N = 3: {_n(res[f'{peer}_N3']['median'])})"
            ratio = s["ratios"].get(f"N{n}" + (f"_{tag}" if tag else ""))
            ratio3 = s["ratios"].get(f"N{n}_vs_mpe2_N3") if not tag else None
            label = f"`{world}`" + (f", `{variants[tag]}`" if tag else "")
            out.append(f"| N = {n} ({label}) | {_n(v['median'])} | {_us(v['p95_us'])} | {(_n(mpe['median']) if mpe else '–') + extra} | "
                       f"{f'{_x(ratio)}' if ratio else '–'}{f' ({_x(ratio3)} against N = 3)' if ratio3 else ''} |")
        turns = [(key, ref, r) for key, v in res.items() for ref, r in v.get("time_ratio_vs", {}).items()]
        if turns:  # each N = 50 variant against the defaults' chunk of the same turn (newer runs)
            def _tag(key: str) -> str:
                t = key.removeprefix("deform_open_N50").removeprefix("_")
                return "the defaults" if not t else f"`{variants[t]}`"

            out += ["", "Each N = 50 variant against a reference's chunk of the same turn, the median over the turns of its time per step over the "
                    "reference's (below 1: faster): " + ", ".join(f"{_tag(k)} over {_tag(ref)} {r:.3f}" for k, ref, r in turns) + "."]
        if "ratios_vs_baseline" in s:  # that commit's env in a child process, right after ours in every round
            parts = []
            for key, r in s["ratios_vs_baseline"].items():
                n = int(key.removeprefix("N"))
                w = "open" if n >= 50 else "corridor"
                base = s.get("baseline_commit", "")[:7]
                parts.append(f"N = {n} {r:.3f}x (ours {_n(res[f'head_{w}_N{n}']['median'])} and `{base}`'s {_n(res[f'baseline_{w}_N{n}']['median'])} "
                             f"steps/s at the median chunk)")
            out += ["", f"The same rounds timed `{s.get('baseline_commit', '')[:7]}`'s env and this code's at each N on the defaults, each in a "
                    f"child process, a chunk of the one right after each of the other's (`--single-baseline-commit`); the median over the chunk "
                    f"pairs of `{s.get('baseline_commit', '')[:7]}`'s time over ours: {', '.join(parts)}."]
        if "profile" in s:  # --single-profile: the steps of the largest N under cProfile
            u = s["profile"]
            tops = ", ".join(f"`{_where(r['function'])}` {r['us_per_step']:.0f} us" for r in u["top_tottime"][:8])
            out += ["", f"`{u['env']}` under cProfile in the same run (`--single-profile`, {_n(u['steps'])} steps after the timing): "
                    f"{_n(u['profiled_us_per_step'])} us per step, against {_n(1e6 / res[u['env']]['median'])} us timed at the median chunk "
                    f"(cProfile adds a cost to every Python call); the most time of their own per step: {tops} "
                    f"(a compiled kernel's row is its whole compiled time; pymunk's C step is inside `chipmunk.py:drive`)."]
    vector = next((d for d in reversed(docs) if "vector" in d), None)
    if vector:
        v, prov = vector["vector"], vector["provenance"]
        t1, t2 = v["torch_threads"]
        mine = v.get("deform_threads")  # ours on as many threads as torch in each group (newer runs)
        twelve = any(f"ratio_lidar12_vs_vmas_torch{t1}" in g.get(f"torch{t1}", {}) for g in v["results"].values())
        head = (f"code version `{prov['code_version']}`, load average {vector['load_average'][0]:.1f} at the start and "
                f"{vector['load_average_end'][0]:.1f} at the end")
        if mine:
            m1, m2 = mine[f"torch{t1}"], mine[f"torch{t2}"]
            out += ["", f"Many worlds, from [`{vector['_file']}`](docs/results/throughput/{vector['_file']}) ({head}; VMAS `navigation` on CPU; "
                    f"two groups of rounds, each measured on its own: torch on {t1} thread beside ours on {m1}, and torch on {t2} beside ours on {m2}):", "",
                    f"| worlds B | ours, {m1} thread, metrics off (env-steps/s) | metrics on | VMAS, torch {t1} thread | ratio | "
                    f"ours, {m2} threads, metrics off | VMAS, torch {t2} threads | ratio |"
                    + (f" ours with VMAS's sensing (12-ray lidar, no camera): ratio on {m1} / {m2} threads |" if twelve else ""),
                    "|---|---|---|---|---|---|---|---|" + ("---|" if twelve else "")]
        else:
            out += ["", f"Many worlds, from [`{vector['_file']}`](docs/results/throughput/{vector['_file']}) ({head}; "
                    f"ours on one thread; VMAS `navigation` on CPU with {t1} torch thread and with {t2}, each group measured beside its own run of ours):", "",
                    f"| worlds B | ours, metrics off (env-steps/s) | metrics on | VMAS, torch {t1} thread | ratio | VMAS, torch {t2} threads | ratio |",
                    "|---|---|---|---|---|---|---|"]
        for b, groups in v["results"].items():
            g1, g2 = groups[f"torch{t1}"], groups.get(f"torch{t2}", {})
            ours = g1["deform_metrics_off"]["env_steps_per_s"]
            on = g1.get("deform_metrics_on", {}).get("env_steps_per_s")
            vm1 = g1[f"vmas_navigation_torch{t1}"]["env_steps_per_s"]
            r1 = g1[f"ratio_vs_vmas_torch{t1}"]
            vm2 = g2.get(f"vmas_navigation_torch{t2}", {}).get("env_steps_per_s")
            r2 = g2.get(f"ratio_vs_vmas_torch{t2}")
            cells = [b[1:], _n(ours), _n(on) if on else "–", _n(vm1), f"{_x(r1)}"]
            if mine:
                ours2 = g2.get("deform_metrics_off", {}).get("env_steps_per_s")
                cells.append(_n(ours2) if ours2 else "–")
            cells += [_n(vm2) if vm2 else "–", f"{_x(r2)}" if r2 else "–"]
            if mine and twelve:
                q1, q2 = g1.get(f"ratio_lidar12_vs_vmas_torch{t1}"), g2.get(f"ratio_lidar12_vs_vmas_torch{t2}")
                cells.append(f"{_x(q1)} / {_x(q2)}" if q1 and q2 else "–")
            out.append("| " + " | ".join(cells) + " |")
        out.append("")
        out.append("Each ratio is ours (metrics off) over VMAS in the same group of rounds; one world (B = 1) always steps on one thread." if mine else
                   "Each ratio is ours (metrics off) over VMAS in the same group of rounds; the second group's own run of ours is in the JSON.")
        if mine and any("deform_kinematic_metrics_off" in g.get(f"torch{t1}", {}) for g in v["results"].values()):
            out += ["", "The same rounds on `dynamics=\"kinematic\"` (the robot model in one compiled call instead of pymunk; metrics off):", "",
                    f"| worlds B | kinematic, {m1} thread (env-steps/s) | ratio to VMAS | kinematic, {m2} threads | ratio to VMAS | "
                    f"kinematic with VMAS's sensing: ratio on {m1} / {m2} threads |", "|---|---|---|---|---|---|"]
            for b, groups in v["results"].items():
                g1, g2 = groups[f"torch{t1}"], groups.get(f"torch{t2}", {})
                k1 = g1["deform_kinematic_metrics_off"]["env_steps_per_s"]
                k2 = g2.get("deform_kinematic_metrics_off", {}).get("env_steps_per_s")
                q1, q2 = g1.get(f"ratio_kinematic_lidar12_vs_vmas_torch{t1}"), g2.get(f"ratio_kinematic_lidar12_vs_vmas_torch{t2}")
                r2 = g2.get(f"ratio_kinematic_vs_vmas_torch{t2}")
                out.append(f"| {b[1:]} | {_n(k1)} | {_x(g1[f'ratio_kinematic_vs_vmas_torch{t1}'])} | {_n(k2) if k2 else '–'} | "
                           f"{f'{_x(r2)}' if r2 else '–'} | {f'{_x(q1)} / {_x(q2)}' if q1 and q2 else '–'} |")
        if mine and any("deform_rotated_metrics_off" in g.get(f"torch{t1}", {}) for g in v["results"].values()):
            out += ["", 'The same rounds with `ray_directions="rotated"` (each ray\'s direction without trigonometry; metrics off):', "",
                    f"| worlds B | pymunk, {m1} thread (env-steps/s) | ratio to VMAS | pymunk, {m2} threads | ratio to VMAS | "
                    f"kinematic, {m1} thread | ratio to VMAS | kinematic, {m2} threads | ratio to VMAS |", "|---|---|---|---|---|---|---|---|---|"]
            for b, groups in v["results"].items():
                g1, g2 = groups[f"torch{t1}"], groups.get(f"torch{t2}", {})
                cells = [b[1:]]
                for tag in ("rotated", "kinematic_rotated"):
                    for g, t in ((g1, t1), (g2, t2)):
                        x = g.get(f"deform_{tag}_metrics_off", {}).get("env_steps_per_s")
                        r = g.get(f"ratio_{tag}_vs_vmas_torch{t}")
                        cells += [_n(x) if x else "–", _x(r) if r else "–"]
                out.append("| " + " | ".join(cells) + " |")
        if "trig_floor" in v:
            f = v["trig_floor"]
            out += ["", f"The exact `cos` and `sin` of one world's {f['rays_per_world']} ray directions alone took {f['us_per_world_step']:.1f} us in the "
                    f"same run (`trig_floor`): one thread could not pass {_n(f['env_steps_per_s_one_thread_at_most'])} env-steps/s with our sensors "
                    f"were that the whole step."]
    def variant(d: dict) -> bool:  # a run of other settings (the update's own hyper-parameters, copies, threads, a smoke test)
        return bool(_ppo_variant(d))

    ppo = next((d for d in reversed(docs) if "ppo" in d and not variant(d)), None)
    if ppo:
        p, prov = ppo["ppo"], ppo["provenance"]
        cells = "; ".join(f"{k}: rollout {_n(x['collect_robot_steps_per_s'])} robot-steps/s, end-to-end {_n(x['train_robot_steps_per_s'])}, "
                          f"update {100 * x['update_share']:.0f} % of the time" for k, x in p["results"].items())
        out += ["", f"PPO, from [`{ppo['_file']}`](docs/results/throughput/{ppo['_file']}) (code version `{prov['code_version']}`; {p['copies']} copies x "
                f"{p['robots']} robots, settings {json.dumps(p['settings'])}, {_torch(p)}"
                f"{'' if 'vector_threads' not in p else ', the vector engine on ' + str(p['vector_threads']) + ' threads'}): {cells}. Vector over copies: rollout "
                f"{_x(p['rollout_ratio'])}x, end-to-end {_x(p['train_ratio'])}x."]
        if "kinematic_rollout_ratio" in p:
            out[-1] += (f" Vector on the kinematic dynamics over copies: rollout {_x(p['kinematic_rollout_ratio'])}x, "
                        f"end-to-end {_x(p['kinematic_train_ratio'])}x.")
        if "baseline_modules" in p:  # runs before it imported this checkout's deform_env in the baseline's child (not shown)
            out[-1] += (f" Vector over the copies of `{p['baseline_commit'][:7]}` (`deform train ppo` when the throughput issue was filed), "
                        f"in the same rounds: rollout {_x(p['rollout_ratio_vs_baseline'])}x, end-to-end {_x(p['train_ratio_vs_baseline'])}x"
                        + (f"; on the kinematic dynamics rollout {_x(p['kinematic_rollout_ratio_vs_baseline'])}x, end-to-end "
                           f"{_x(p['kinematic_train_ratio_vs_baseline'])}x" if "kinematic_rollout_ratio_vs_baseline" in p else "") + ".")
        profiled = ppo if "update_profile" in p else next((d for d in reversed(docs) if "update_profile" in d.get("ppo", {}) and not variant(d)), None)
        if profiled:
            u = profiled["ppo"]["update_profile"]
            where = "the JSON" if profiled is ppo else f"[`{profiled['_file']}`](docs/results/throughput/{profiled['_file']}), code version `{profiled['provenance']['code_version']}`"
            tops = ", ".join(f"`{_fn(r['function'])}` {100 * r['share']:.0f} %" for r in u["top_tottime"][:4])
            out[-1] += (f" One update of the vector run under cProfile (`update_profile` in {where}): {u['update_s']:.2f} s for "
                        f"{u['gradient_steps']} gradient steps on {_n(u['samples'])} samples; the most time of their own: {tops}.")
        for d in docs:
            if "ppo" in d and variant(d) and d["provenance"]["date"] >= ppo["provenance"]["date"]:
                q = d["ppo"]
                other = "" if d["provenance"]["code_version"] == prov["code_version"] else f", code version `{d['provenance']['code_version']}`"
                out[-1] += (f" With {q['copies']} copies, the vector engine on {q.get('vector_threads', 1)} threads, {_torch(q)}, the update's `n_epochs` "
                            f"{q['settings']['n_epochs']} and `batch_size` {q['settings']['batch_size']} "
                            f"([`{d['_file']}`](docs/results/throughput/{d['_file']}){other}): update {100 * q['results']['vector (VectorVecEnv)']['update_share']:.0f} % "
                            f"of the vector run's time, vector over copies rollout {_x(q['rollout_ratio'])}x, end-to-end {_x(q['train_ratio'])}x"
                            + (f"; over `{q['baseline_commit'][:7]}`'s copies rollout {_x(q['rollout_ratio_vs_baseline'])}x, end-to-end {_x(q['train_ratio_vs_baseline'])}x"
                               if "baseline_modules" in q else "")
                            + (f" (kinematic dynamics: {_x(q['kinematic_rollout_ratio_vs_baseline'])}x, {_x(q['kinematic_train_ratio_vs_baseline'])}x)"
                               if "kinematic_train_ratio_vs_baseline" in q else "") + ".")
    if loaded:
        out += ["", _under_load(loaded[-1])]
    return "\n".join(out).strip()


def _under_load(d: dict) -> str:
    """A sentence of the newest run with busy processes beside it."""
    prov, parts = d["provenance"], []
    if "single" in d:
        s = d["single"]
        res = s["results"]
        cells = [f"N = 4 {_n(res['deform_corridor_N4']['median'])} steps/s ({_x(s['ratios']['N4'])}x MPE2 in the same rounds)"]
        for key, tag in (("deform_open_N50", "N = 50"), ("deform_open_N50_threads2", "N = 50 with `threads=2`"),
                         ("deform_open_N50_kinematic", 'N = 50 with `dynamics="kinematic"`'),
                         ("deform_open_N50_kinematic_threads2", 'N = 50 with `dynamics="kinematic", threads=2`'),
                         ("deform_open_N50_lazy_infos", "N = 50 with `lazy_infos=True`"),
                         ("deform_open_N50_kinematic_lazy_infos", 'N = 50 with `dynamics="kinematic", lazy_infos=True`'),
                         ("deform_open_N50_rotated", 'N = 50 with `ray_directions="rotated"`'),
                         ("deform_open_N50_kinematic_lazy_infos_rotated", 'N = 50 with `dynamics="kinematic", lazy_infos=True, ray_directions="rotated"`')):
            if key in res:
                cells.append(f"{tag} {_n(res[key]['median'])} (p95 step {_us(res[key]['p95_us'])})")
        parts.append("single env " + ", ".join(cells))
    if "vector" in d:
        v = d["vector"]
        cells = []
        for b in ("B1024", "B4096"):
            for th in v["torch_threads"]:
                g = v["results"].get(b, {}).get(f"torch{th}", {})
                if g:
                    cells.append(f"B = {b[1:]}, {th} thread{'s' if th > 1 else ''}: {_x(g[f'ratio_vs_vmas_torch{th}'])} "
                                 f"({_x(g[f'ratio_kinematic_vs_vmas_torch{th}'])} kinematic)" if f"ratio_kinematic_vs_vmas_torch{th}" in g
                                 else f"B = {b[1:]}, {th} thread{'s' if th > 1 else ''}: {_x(g[f'ratio_vs_vmas_torch{th}'])}")
        parts.append("many worlds over VMAS " + "; ".join(cells))
    return (f"Under load, from [`{d['_file']}`](docs/results/throughput/{d['_file']}) (code version `{prov['code_version']}`, {d['load']} busy "
            f"process{'es' if d['load'] > 1 else ''} beside the run, load average {d['load_average'][0]:.1f} at the start and "
            f"{d['load_average_end'][0]:.1f} at the end): " + "; ".join(parts) + ".")


def test_the_readme_throughput_tables_match_their_runs():
    text = (ROOT / "README.md").read_text()
    m = re.search(re.escape(BEGIN) + r"\n(.*?)\n" + re.escape(END), text, re.S)
    assert m, "README.md lacks the env-throughput markers"
    assert m.group(1) == render(), "README's throughput tables differ from docs/results/throughput/*.json: run `python tests/test_throughput_doc.py --write`"


LEDGER_BEGIN, LEDGER_END = "<!-- env-throughput-ledger:begin -->", "<!-- env-throughput-ledger:end -->"
SINGLE_AT_LEAST, N50_AT_LEAST, VECTOR_AT_LEAST, ROLLOUT_AT_LEAST, TRAIN_AT_LEAST = 2.0, 1500.0, 2.0, 5.0, 3.0


def _code(d: dict) -> str:
    """A run's commit, seven hex digits (``.dirty`` kept: the stamp is taken when the run ends)."""
    v = d["provenance"]["code_version"].split("+g")[-1]
    return v[:7] + (".dirty" if v.endswith(".dirty") else "")


def _link(d: dict) -> str:
    return f"[`{d['_file'].removesuffix('.json')}`](docs/results/throughput/{d['_file']})"


def _machine(d: dict) -> str:
    """The kind of machine a run was made on: its CPU's name and, where recorded, NumPy's SIMD
    level (``EPYC, AVX2``); ratios against the torch-based peers move with it."""
    cpu = d["provenance"].get("cpu", "")
    name = "Xeon" if "Xeon" in cpu else "EPYC" if "EPYC" in cpu else cpu or "?"
    numerics = d["provenance"].get("numerics")
    return f"{name}, {numerics.split('/')[-1]}" if numerics else name


def _of(hits: list[tuple[str, bool]]) -> str:
    """``k of n`` over ``(machine, hit)`` pairs, and by machine where the rows have several."""
    kinds = sorted({m for m, _ in hits})
    text = f"{sum(h for _, h in hits)} of {len(hits)}"
    if len(kinds) > 1:
        text += " [" + "; ".join(f"{k} {sum(h for m, h in hits if m == k)} of {sum(m == k for m, _ in hits)}" for k in kinds) + "]"
    return text


def _all_four(got: dict, key: str) -> bool:
    """Whether a many-worlds ratio reaches the line at B = 1 024 and 4 096 on one thread and on two."""
    xs = [x for b in ("B1024", "B4096") for x in got[key, b]]
    return len(xs) == 4 and min(xs) >= VECTOR_AT_LEAST


def render_ledger() -> str:
    """Every quiet run against each acceptance line of the throughput issue, with the counts.

    One table per section: a row per committed run with nothing started beside it (the runs
    under load are in the tables block's last sentence), its code, and each figure beside the
    line the issue asks.  The counts are over the rows that measure a figure, and over the rows
    of the newest code; a figure the run did not measure is a dash.
    """
    quiet = [d for d in _runs() if not d.get("load")]
    out: list[str] = []

    single = [d for d in quiet if "single" in d and "deform_open_N50" in d["single"]["results"]]
    variants = (("kinematic", "kinematic"), ("lazy_infos", "lazy infos"), ("kinematic_lazy_infos", "kinematic, lazy infos"),
                ("rotated", "rotated rays"), ("kinematic_lazy_infos_rotated", "kinematic, lazy infos, rotated rays"),
                ("threads2", "threads=2"), ("kinematic_threads2", "kinematic, threads=2"))
    out += ["Single env (N = 4 on `corridor` against MPE2 `simple_spread` in the same rounds; N = 50 on `open`, steps/s at the "
            "median chunk; the paired column is a named commit's time per step over ours, each in a child process, chunk by chunk):", "",
            "| run | code | machine | load at start | MPE2, N = 4 | N = 4 ratio (2 asked) | N = 50, defaults (1 500 asked) | N = 50, fastest setting | "
            "paired over: N = 4 / 12 / 50 |", "|---|---|---|---|---|---|---|---|---|"]
    newest = _code(single[-1])  # the counts "of code ..." are over the newest row's code, section by section
    hits4, hits50, hits50_any, new4, new50 = [], [], [], [], []
    for d in single:
        s, res = d["single"], d["single"]["results"]
        peer = s["peer"]
        n4, n50 = s["ratios"].get("N4"), res["deform_open_N50"]["median"]
        best = max(((res[f"deform_open_N50_{k}"]["median"], label) for k, label in variants if f"deform_open_N50_{k}" in res), default=None)
        paired = s.get("ratios_vs_baseline")
        cells = [_link(d), f"`{_code(d)}`", _machine(d), f"{d['load_average'][0]:.1f}", _n(res[f"{peer}_N4"]["median"]) if f"{peer}_N4" in res else "–",
                 _x(n4) if n4 else "–", _n(n50), f"{_n(best[0])} ({best[1]})" if best else "–",
                 (f"`{s['baseline_commit'][:7]}`: " + " / ".join(f"{paired[k]:.3f}" for k in ("N4", "N12", "N50") if k in paired)) if paired else "–"]
        out.append("| " + " | ".join(cells) + " |")
        if n4:
            hits4.append((_machine(d), n4 >= SINGLE_AT_LEAST))
        hits50.append((_machine(d), n50 >= N50_AT_LEAST))
        hits50_any.append((_machine(d), max(n50, best[0] if best else 0.0) >= N50_AT_LEAST))
        if _code(d) == newest:
            new4.append((_machine(d), bool(n4) and n4 >= SINGLE_AT_LEAST))
            new50.append((_machine(d), n50 >= N50_AT_LEAST))
    out += ["", "Counts (the runs at the line or past it, of the runs that measure it; by machine in brackets):", "",
            f"- N = 4 at 2x MPE2 or more: {_of(hits4)}; of code `{newest}`: {_of(new4)}.",
            f"- N = 50 at 1 500 steps/s or more on the defaults (pymunk, exact rays, eager infos, one thread): {_of(hits50)}; "
            f"of code `{newest}`: {_of(new50)}.",
            f"- N = 50 at 1 500 steps/s or more on the defaults or one of the other settings timed: {_of(hits50_any)}."]

    vector = [d for d in quiet if "vector" in d]
    out += ["", "Many worlds (VMAS `navigation`, 4 agents with lidar, on CPU, in the same rounds; each ratio is ours, metrics off, over VMAS "
            "in the same group of rounds, torch and ours on 1 thread / on 2; \"VMAS's sensing\" is ours with a 12-ray lidar and no camera on "
            "`dynamics=\"kinematic\"`):", "",
            "| run | code | machine | VMAS env-steps/s, B = 1 024 | B = 4 096 | ours (defaults), B = 1 024 | B = 4 096 | "
            "VMAS's sensing, kinematic, B = 1 024 | B = 4 096 |", "|---|---|---|---|---|---|---|---|---|"]
    newest = _code(vector[-1])
    hits_def, hits_twelve, new_twelve = [], [], []
    for d in vector:
        v = d["vector"]
        ts = v["torch_threads"]
        mine = v.get("deform_threads")
        row = [_link(d), f"`{_code(d)}`", _machine(d)]


        for key in ("vmas_navigation_torch{t}",):
            for b in ("B1024", "B4096"):
                g = v["results"].get(b, {})
                xs = [g.get(f"torch{t}", {}).get(key.format(t=t), {}).get("env_steps_per_s") for t in ts]
                row.append(" / ".join(_n(x) for x in xs if x) or "–")
        got = {}
        for key in ("ratio_vs_vmas_torch{t}", "ratio_kinematic_lidar12_vs_vmas_torch{t}"):
            for b in ("B1024", "B4096"):
                xs = [x for t in ts if (x := v["results"].get(b, {}).get(f"torch{t}", {}).get(key.format(t=t)))]
                text = " / ".join(_x(x) for x in xs)
                row.append((text + ("" if mine else " (ours on 1 thread in both)")) if text else "–")
                got[key, b] = xs
        out.append("| " + " | ".join(row) + " |")
        hits_def.append((_machine(d), _all_four(got, "ratio_vs_vmas_torch{t}")))
        if got["ratio_kinematic_lidar12_vs_vmas_torch{t}", "B1024"]:
            hits_twelve.append((_machine(d), _all_four(got, "ratio_kinematic_lidar12_vs_vmas_torch{t}")))
            if _code(d) == newest:
                new_twelve.append(hits_twelve[-1])
    out += ["", "Counts (2x VMAS or more at B = 1 024 and at B = 4 096, on 1 thread and on 2, all four; by machine in brackets):", "",
            f"- ours on the defaults: {_of(hits_def)};",
            f"- VMAS's sensing on the kinematic dynamics: {_of(hits_twelve)}; of code `{newest}`: {_of(new_twelve)}."]

    ppo = [d for d in quiet if "ppo" in d and "baseline_modules" in d["ppo"]]
    out += ["", "PPO (the benchmark's 32 copies x 4 robots unless the settings say otherwise; each ratio is the vector engine's robot-steps/s "
            "over the copies of `764964b`, `deform train ppo` when the throughput issue was filed, in the same rounds):", "",
            "| run | code | machine | settings changed | rollout (5x asked) | end to end (3x asked) | end to end, kinematic | update's share of the vector run |",
            "|---|---|---|---|---|---|---|---|"]
    newest = _code([d for d in ppo if not _ppo_variant(d)][-1])
    hits_roll, hits_train, hits_kin, new_train = [], [], [], []
    trained_roll, trained_train = [], []  # as `deform train ppo` runs each engine (torch's default threads)
    for d in ppo:
        p = d["ppo"]
        changed = _ppo_variant(d)
        kin = p.get("kinematic_train_ratio_vs_baseline")
        share = p["results"].get("vector (VectorVecEnv)", {}).get("update_share")
        out.append(f"| {_link(d)} | `{_code(d)}` | {_machine(d)} | {f'`{changed}`' if changed else '–'} | {_x(p['rollout_ratio_vs_baseline'])}x | "
                   f"{_x(p['train_ratio_vs_baseline'])}x | {f'{_x(kin)}x' if kin else '–'} | {f'{100 * share:.0f} %' if share else '–'} |")
        if changed == "--ppo-torch-threads 0":
            trained_roll.append((_machine(d), p["rollout_ratio_vs_baseline"] >= ROLLOUT_AT_LEAST))
            trained_train.append((_machine(d), p["train_ratio_vs_baseline"] >= TRAIN_AT_LEAST))
        if not changed:
            hits_roll.append((_machine(d), p["rollout_ratio_vs_baseline"] >= ROLLOUT_AT_LEAST))
            hits_train.append((_machine(d), p["train_ratio_vs_baseline"] >= TRAIN_AT_LEAST))
            if kin:
                hits_kin.append((_machine(d), kin >= TRAIN_AT_LEAST))
            if _code(d) == newest:
                new_train.append(hits_train[-1])
    out += ["", "Counts (by machine in brackets):", "",
            f"- on the benchmark's own settings: rollout at 5x or more {_of(hits_roll)}; end to end at 3x or more {_of(hits_train)}, "
            f"of code `{newest}` {_of(new_train)}, on the kinematic dynamics {_of(hits_kin)};",
            f"- as `deform train ppo` runs each engine (`--ppo-torch-threads 0`: torch's default threads for the copies, `764964b`'s copies "
            f"and the vector engine's updates, one torch thread for the vector engine's rollouts): rollout at 5x or more {_of(trained_roll)}, "
            f"end to end at 3x or more {_of(trained_train)};",
            "- the other rows with changed settings are not counted."]
    return "\n".join(out).strip()


def test_the_readme_throughput_ledger_matches_its_runs():
    text = (ROOT / "README.md").read_text()
    m = re.search(re.escape(LEDGER_BEGIN) + r"\n(.*?)\n" + re.escape(LEDGER_END), text, re.S)
    assert m, "README.md lacks the env-throughput-ledger markers"
    assert m.group(1) == render_ledger(), ("README's throughput ledger differs from docs/results/throughput/*.json: "
                                           "run `python tests/test_throughput_doc.py --write`")


def write() -> None:
    """Paste both rendered blocks between their markers in README.md."""
    path = ROOT / "README.md"
    text = path.read_text()
    for begin, end, block in ((BEGIN, END, render()), (LEDGER_BEGIN, LEDGER_END, render_ledger())):
        pattern = re.escape(begin) + r"\n(?:.*?\n)?" + re.escape(end)
        if not re.search(pattern, text, re.S):
            raise SystemExit(f"README.md lacks the markers {begin} ... {end}")
        new = f"{begin}\n{block}\n{end}"
        text = re.sub(pattern, lambda _, new=new: new, text, flags=re.S)
    path.write_text(text)


if __name__ == "__main__":
    import sys

    if sys.argv[1:] != ["--write"]:
        raise SystemExit("usage: python tests/test_throughput_doc.py --write  (renders the README's throughput blocks from the runs)")
    write()
