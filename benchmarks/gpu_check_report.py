"""gpu_check.md from gpu_check.json: one table of the parts, then one table per part."""

from __future__ import annotations

from pathlib import Path


def fmt(x, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{digits}g}" if abs(x) < 1e-2 or abs(x) >= 1e5 else f"{x:.{digits}f}"
    return str(x)


def ok(x: bool | None) -> str:
    """A check's verdict: a failure stands out."""
    return "-" if x is None else "yes" if x else "**no**"


def table(header: list[str], rows: list[list]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    lines += ["| " + " | ".join(fmt(c) for c in row) + " |" for row in rows]
    return lines + [""]


def env_section(r: dict) -> list[str]:
    env = r.get("env", {})
    lines = ["## 1. Environment", ""] + table(["item", "value"], [[k, v] for k, v in env.items()])
    if "matmul" in r:
        m = r["matmul"]
        rates = ", ".join(f"{x:.1f}" for x in m["bf16_tflops"])
        lines += [f"Dense bf16 matmul {m['n']}^3 x {m['reps']}: {rates} TFLOP/s (three runs)"]
        if env.get("datasheet_bf16_tflops"):
            share = m["best"] / env["datasheet_bf16_tflops"]
            lines[-1] += f", best {share:.0%} of the datasheet's {env['datasheet_bf16_tflops']}"
        if "matmul_tf32_tflops" in r:
            lines[-1] += f"; TF32 fp32 matmul {r['matmul_tf32_tflops']:.1f} TFLOP/s"
        lines += [""]
    return lines


def correctness_section(r: dict) -> list[str]:
    s = r.get("setup", {})
    lines = [
        "## 2. Correctness against the CPU in fp32",
        "",
        f"{s.get('preset')}, one fixed batch of {s.get('pairs')} view pairs (seed 0); "
        f"CPU fp32 loss {fmt(r.get('cpu_fp32_loss'), 7)}.",
        "",
    ]
    rows = [
        [
            x["precision"],
            f"{x['loss']:.7f}",
            x["loss_rel"],
            x["grad_rel_l2"],
            f"{x['grad_cosine']:.6f}",
            f"{x['worst_tensor']} ({x['worst_tensor_rel']:.2g})",
            f"{x['tolerance']['loss_rel']:g} / {x['tolerance']['grad_rel_l2']:g}",
            ok(x["ok"]),
        ]
        for x in r.get("runs", [])
    ]
    lines += table(
        ["device run", "loss", "loss rel. diff", "grad rel. L2", "grad cosine",
         "worst tensor (rel.)", "tolerance loss / grad", "within"],
        rows,
    )  # fmt: skip
    if "crops" in r:
        c = r["crops"]
        lines += [
            f"data.crops device against Pillow on the CPU, {c['views']} view pairs: source max "
            f"{c['source']['max']} (mean {c['source']['mean']:.4f}), target max "
            f"{c['target']['max']} (mean {c['target']['mean']:.4f}) grey levels; tolerance "
            f"{c['tolerance_grey_levels']}: {'within' if c['ok'] else '**outside**'}",
            "",
        ]
    return lines


def steps_section(r: dict) -> list[str]:
    before, after = r.get("matmul_before_tflops"), r.get("matmul_after_tflops")
    measured = (before + after) / 2 if before and after else before
    sheet = r.get("datasheet_bf16_tflops")
    lines = [
        "## 3. Bare training steps (fixed synthetic views, fused AdamW, TF32 on)",
        "",
        f"bf16 matmul measured in this process: {fmt(before, 4)} / {fmt(after, 4)} TFLOP/s "
        f"(before / after); datasheet {fmt(sheet)}.",
        "",
    ]

    def row(x: dict) -> list:
        if "oom" in x or "error" in x:
            what = "out of memory" if "oom" in x else f"failed: {x['error'][:120]}"
            return [x["preset"], x["precision"], x["compile"], x["pairs"], what] + [""] * 6
        mfu_sheet = x["model_tflops"] / sheet if sheet else None
        mfu_meas = x["model_tflops"] / measured if measured else None
        compile_s = x["first_step_s"] - x["step_s"] if x["compile"] else None
        return [
            x["preset"], x["precision"], x["compile"], x["pairs"], f"{x['pairs_s']:.1f}",
            f"{x['model_tflops']:.1f}", fmt(mfu_sheet), fmt(mfu_meas),
            f"{x['peak_gb']:.2f}", fmt(x.get("estimate_gib")), fmt(compile_s),
        ]  # fmt: skip

    header = ["preset", "precision", "compiled", "pairs/step", "pairs/s", "model TFLOP/s",
              "MFU datasheet", "MFU measured", "peak GiB", "estimate GiB", "compile s"]  # fmt: skip
    lines += table(header, [row(x) for x in r.get("rows", [])])
    if r.get("doubling"):
        lines += ["Doubling search (3 timed steps each):", ""]
        lines += table(header, [row(x) for x in r["doubling"]])
    if "largest_fit" in r:
        f = r["largest_fit"]
        lines += [f"Largest micro-batch that fit: {fmt(f['pairs'])} view pairs (searched to "
                  f"{f['searched_to']}, limit {f['limit']}).", ""]  # fmt: skip
    if "compile_skipped" in r:
        lines += [f"torch.compile: {r['compile_skipped']}", ""]
    return lines


def pipeline_section(r: dict, bare: float | None) -> list[str]:
    lines = ["## 4. The real pipeline: `crobo pretrain` on prepared shards, data.crops device", ""]
    if "clips" in r:
        c = r["clips"]
        lines += [
            f"{c['count']} clips of {c['frames']} frames at {c['size'][0]}x{c['size'][1]} made "
            f"in {c['seconds']:.1f} s, prepared to shards in {fmt(r.get('prepare_seconds'))} s.",
            "",
        ]
    if "command" in r:
        lines += [f"`{r['command']}`", ""]
    res = r.get("result")
    if res:
        ratio = res["pairs_s"] / bare if bare else None
        lines += table(
            ["workers", "precision", "pairs/s (real run)", "bare step pairs/s", "real / bare",
             "loader CPU cores busy", "share of the cores", "main process cores", "exit"],
            [[res["workers"], res.get("precision"), f"{res['pairs_s']:.1f}", fmt(bare), fmt(ratio),
              f"{res['loader_cpu_cores']:.2f}", fmt(res["loader_cpu_share"]),
              f"{res['main_cpu_cores']:.2f}", res["exit_code"]]],
        )  # fmt: skip
        lines += [f"{res['steps_timed']} steps of {res['pairs_per_step']} pairs timed over "
                  f"{res['window_s']:.0f} s; checkpoint on SIGTERM: "
                  f"{fmt(res['checkpoint'])}.", ""]  # fmt: skip
    elif "stopped" in r:
        lines += [r["stopped"], ""]
    return lines


def torchrun_section(r: dict) -> list[str]:
    lines = ["## 5. torchrun --nproc_per_node=1", ""]
    res = r.get("result")
    if res:
        vs = r.get("against_part2", {})
        lines += table(
            ["backend", "world", "init s", "DDP loss", "same batch without DDP", "rel. diff",
             "part 2's fp32 loss", "rel. diff", "all-reduce", "within 1e-6"],
            [[res["backend"], res["world_size"], f"{res['init_s']:.2f}",
              f"{res['ddp_loss']:.7f}", f"{res['plain_loss']:.7f}", res["rel"],
              fmt(vs.get("loss"), 7), fmt(vs.get("rel")), ok(res["all_reduce_ok"]),
              ok(res["ok"] and vs.get("ok", True))]],
        )  # fmt: skip
    return lines


def write_report(report: dict, path: Path) -> Path:
    parts = report["parts"]
    env = parts.get("env", {}).get("result", {}).get("env", {})
    title = env.get("device") or "device not read (env not run)"
    kind = "smoke test on the CPU (tiny sizes: no figure here is a GPU figure)"
    lines = [
        f"# gpu_check: {title}",
        "",
        f"{report['date']}; {kind if report['smoke'] else 'GPU sizes'}; budget "
        f"{report['budget_s']:.0f} s, took {report['seconds']:.0f} s.",
        "",
    ]
    lines += table(
        ["part", "status", "seconds", "share s"],
        [
            [k, v["status"], f"{v['seconds']:.1f}", f"{v.get('share_s', 0):.0f}"]
            for k, v in parts.items()
        ],
    )
    result = {k: v.get("result", {}) for k, v in parts.items()}
    bare = next(
        (
            x["pairs_s"]
            for x in result.get("steps", {}).get("rows", [])
            if "pairs_s" in x and not x["compile"]
        ),
        None,
    )
    sections = {
        "env": env_section,
        "correctness": correctness_section,
        "steps": steps_section,
        "pipeline": lambda r: pipeline_section(r, bare),
        "torchrun": torchrun_section,
    }
    for name, section in sections.items():
        if result.get(name):
            lines += section(result[name])
    path.write_text("\n".join(lines) + "\n")
    return path
