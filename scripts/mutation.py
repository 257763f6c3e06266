"""Mutation testing of coupled_ds_ros/control/ and coupled_ds_ros/core/ with mutmut; writes docs/testing.md.

    python scripts/mutation.py [--only control|core ...] [--keep] [--jobs N] [--report-only] [--out docs/testing.md]
    make mutation

mutmut's settings (what it copies, which test files it runs) are the ``[mutmut]`` section of setup.cfg: the
fast fake-clock unit tests only (no rclpy, no DDS). Each package is one ``mutmut run`` with one worker
(``--jobs N``: N), at nice 15 (the machine is shared). ``--keep`` reuses ``mutants/`` (mutmut then re-checks
only what changed); without it the run starts from scratch. ``--report-only`` writes the document from the
results on disk.

Surviving mutants judged equivalent (no behaviour changes) are listed with the reason in
test/mutation_equivalent.toml, keyed by a description that does not depend on mutmut's numbering::

    [[equivalent]]
    mutant = "coupled_ds_ros.control.gripper:ConvergenceMonitor.rearm: self.fired = False → self.fired = None"
    why = "..."

The key is ``module:function: removed line(s) → added line(s)`` (stripped, ``; ``-joined), as this script prints
for every survivor.
"""

from __future__ import annotations

import argparse
import ast
import configparser
import datetime
import hashlib
import importlib.metadata
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("control", "core")
EQUIVALENT_FILE = ROOT / "test" / "mutation_equivalent.toml"
CAUGHT = ("killed", "timeout")  # a test failed, or the mutant made the tests hang (mutmut's timeout)
MODEL_ENV = "COUPLED_DS_TEST_MODEL_FILE"  # test/conftest.py: load the default DS from this file


@dataclass
class Mutant:
    name: str  # mutmut's (numbered) name
    status: str
    module: str = ""
    function: str = ""
    diff: str = ""
    key: str = ""  # the stable description


@dataclass
class ModuleScore:
    module: str
    statuses: Counter = field(default_factory=Counter)
    equivalent: int = 0

    @property
    def total(self) -> int:
        return sum(self.statuses.values())

    @property
    def caught(self) -> int:
        return sum(self.statuses[s] for s in CAUGHT)


def split_name(name: str) -> tuple[str, str]:
    """``coupled_ds_ros.control.ik_supervisor.xǁIkSupervisorǁ_ramp_down__mutmut_3`` → (module, ``Class.method``)."""
    parts = name.split(".")
    for i, part in enumerate(parts):
        if part.startswith(("x_", "xǁ")):
            func = ".".join(parts[i:]).rsplit("__mutmut_", 1)[0]
            func = func[2:] if func.startswith("x_") else ".".join(p for p in func[2:].split("ǁ") if p)
            return ".".join(parts[:i]), func
    return name.rsplit("__mutmut_", 1)[0], ""


def stable_key(module: str, function: str, diff: str) -> str:
    """``module:function: removed → added`` from a unified diff."""
    removed, added = [], []
    for line in diff.splitlines():
        if line.startswith(("---", "+++", "@@")):
            continue
        if line.startswith("-"):
            removed.append(" ".join(line[1:].split()))
        elif line.startswith("+"):
            added.append(" ".join(line[1:].split()))
    return f"{module}:{function}: {'; '.join(removed)} → {'; '.join(added)}"


def mutmut(args: list[str], *, nice: bool = False, capture: bool = True,
           env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    preexec = (lambda: os.nice(15)) if nice else None
    return subprocess.run([sys.executable, "-m", "mutmut", *args], cwd=ROOT, text=True, preexec_fn=preexec, env=env,
                          stdout=subprocess.PIPE if capture else None, stderr=subprocess.STDOUT if capture else None,
                          check=False)


def fit_default_model() -> Path:
    """The default DS fitted by the unmutated code, saved where test/conftest.py loads it (``MODEL_ENV``)."""
    path = ROOT / ".cache" / "mutation" / "default_ds.npz"
    code = ("import sys; from coupled_ds_ros.core.coupled_ds import CoupledDS; "
            "from coupled_ds_ros.core.demonstration import load_demonstration; "
            "from coupled_ds_ros.core.model_io import save_model; from coupled_ds_ros.paths import config_file; "
            "save_model(sys.argv[1], CoupledDS.fit(load_demonstration(config_file('default_demo.csv'))))")
    subprocess.run([sys.executable, "-c", code, str(path)], cwd=ROOT, check=True)
    return path


def read_results() -> list[Mutant]:
    out = mutmut(["results", "--all", "true"])
    if out.returncode != 0:
        raise SystemExit(f"mutmut results failed:\n{out.stdout}")
    mutants = []
    for line in out.stdout.splitlines():
        m = re.match(r"^\s+(\S+__mutmut_\d+): (.+)$", line)
        if m:
            mutant = Mutant(m.group(1), m.group(2).strip())
            mutant.module, mutant.function = split_name(mutant.name)
            mutants.append(mutant)
    return mutants


def fill_diffs(mutants: list[Mutant]) -> None:
    """Each mutant's diff (mutmut's own ``show``, in one process for all of them) and its stable key."""
    code = ("import json, sys; from mutmut.mutation.diff_apply import get_diff_for_mutant; "
            "print(json.dumps({n: get_diff_for_mutant(n, path=p) for n, p in json.load(sys.stdin)}))")
    names = [(m.name, m.module.replace(".", "/") + ".py") for m in mutants]
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, input=json.dumps(names), text=True,
                         capture_output=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"reading the mutants' diffs failed:\n{out.stderr}")
    diffs = json.loads(out.stdout)
    for m in mutants:
        m.diff = diffs[m.name]
        m.key = stable_key(m.module, m.function, m.diff)


def load_equivalent() -> dict[str, str]:
    if not EQUIVALENT_FILE.exists():
        return {}
    data = tomllib.loads(EQUIVALENT_FILE.read_text(encoding="utf-8"))
    judged = {}
    for entry in data.get("equivalent", []):
        if not {"mutant", "why"} <= entry.keys():
            raise SystemExit(f"{EQUIVALENT_FILE.name}: an entry needs 'mutant' and 'why', got {sorted(entry)}")
        judged[entry["mutant"]] = entry["why"]
    return judged


def mutmut_settings() -> dict[str, list[str]]:
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg", encoding="utf-8")
    return {k: [x for x in v.split("\n") if x] for k, v in cfg["mutmut"].items()}


def not_mutated_functions(package: str) -> list[str]:
    """Functions mutmut leaves alone, read from the source: decorated ones (mutmut 3 mutates no decorated
    function but ``@staticmethod``/``@classmethod``: here the numba ``@jit`` kernels and properties) and
    those marked ``# pragma: no mutate block``."""
    found = []
    for path in sorted((ROOT / "coupled_ds_ros" / package).glob("*.py")):
        source = path.read_text(encoding="utf-8")
        lines = source.splitlines()
        module = f"coupled_ds_ros.{package}.{path.stem}"
        tree = ast.parse(source)
        scoped = [(node, "") for node in tree.body]
        scoped += [(item, f"{node.name}.") for node in tree.body if isinstance(node, ast.ClassDef)
                   for item in node.body]
        for node, owner in scoped:
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            names = [ast.unparse(d) for d in node.decorator_list]
            line = lines[node.lineno - 1]
            if names and names not in (["staticmethod"], ["classmethod"]):
                found.append(f"`{module}.{owner}{node.name}` (@{', @'.join(names)})")
            elif "pragma: no mutate block" in line:
                found.append(f"`{module}.{owner}{node.name}` (pragma: {line.split('block', 1)[1].strip()})")
    return found


def git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, text=True, capture_output=True, check=False).stdout.strip()


def write_report(out_path: Path, mutants: list[Mutant], runs: list[dict],
                 packages: list[str]) -> tuple[dict[str, ModuleScore], list[Mutant]]:
    judged = load_equivalent()
    scores: dict[str, ModuleScore] = {}
    survivors = []
    for m in mutants:
        pkg = m.module.split(".")[1] if m.module.count(".") >= 1 else ""
        if pkg not in packages:
            continue
        scores.setdefault(m.module, ModuleScore(m.module)).statuses[m.status] += 1
        if m.status not in (*CAUGHT, "not checked"):
            survivors.append(m)
    fill_diffs(survivors)
    for m in survivors:
        if m.key in judged:
            scores[m.module].equivalent += 1
    settings = mutmut_settings()
    version = importlib.metadata.version("mutmut")
    commit = git("rev-parse", "--short", "HEAD")
    dirty = " (with uncommitted changes)" if git("status", "--porcelain", "--untracked-files=no") else ""
    lines = [
        "# Testing: mutation score of control/ and core/",
        "",
        "Generated by `scripts/mutation.py` (`make mutation`); do not edit by hand. Surviving mutants judged",
        "equivalent are read from `test/mutation_equivalent.toml` (the judgement and its reason live there).",
        "",
        f"- Tool: mutmut {version} (pinned in requirements-dev.txt), nice 15; the workers of each run are its "
        "`--max-children` below.",
        f"- Report written {_now()} from the results in `mutants/` (code at commit {commit}{dirty}).",
        "- Tests run against each mutant (setup.cfg `[mutmut]`; mutmut runs, per mutant, the ones among these",
        "  that executed the mutated function in its clean run): "
        + ", ".join(f"`{t}`" for t in settings.get("pytest_add_cli_args_test_selection", [])) + "; "
        + " ".join(f"`{a}`" for a in settings.get("pytest_add_cli_args", [])) + ".",
        "- Caught = killed (a test failed) + timeout (the tests ran past mutmut's limit on the mutant). Score =",
        "  caught / mutants checked; the last column also leaves out the survivors judged equivalent. A mutant",
        "  is *not checked* when its run was stopped (at a deadline) before it came to it.",
        "",
        "Runs (from the checkout root; `mutants/mutation_runs.json`):",
        "",
    ]
    for r in runs:
        stop = ("; **stopped at the deadline**" if r.get("stopped_at_deadline")
                else "; **stopped by hand**" if r.get("stopped_by_hand") else "")
        changed = r.get("changed_files") or []
        lines.append(f"- {r['package']}/, {r.get('mode', '')}{stop}: {r['started']} – {r.get('finished', '?')} "
                     f"({r.get('minutes', '?')} min), code at {r['commit']}"
                     + (f"; changed files: {', '.join(f'`{c}`' for c in changed)}" if changed else "") + ".")
        jit = r.get("NUMBA_DISABLE_JIT")
        numba = "" if jit is None else (f" (NUMBA_DISABLE_JIT={jit or 'unset'}: the numba kernels ran "
                                        f"{'as Python' if jit not in ('', '0') else 'compiled'})")
        lines.append(f"  `{r['command']}`{numba}")
    if not runs:
        lines.append("- none recorded")
    lines.append("")
    for pkg in packages:
        rows = sorted((s for s in scores.values() if s.module.split(".")[1] == pkg), key=lambda s: s.module)
        lines += [f"## coupled_ds_ros/{pkg}/", ""]
        if not rows:
            lines += ["Not run.", ""]
            continue
        lines += ["| module | mutants | checked | killed | timeout | survived | no tests | other | score | "
                  "equivalent | score without them |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        total = ModuleScore(f"coupled_ds_ros/{pkg}/ (all)")
        for s in [*rows, total]:
            if s is not total:
                total.statuses.update(s.statuses)
                total.equivalent += s.equivalent
            st = s.statuses
            checked = s.total - st["not checked"]
            other = checked - sum(st[k] for k in ("killed", "timeout", "survived", "no tests"))
            real = checked - s.equivalent
            name = f"**{s.module}**" if s is total else f"`{s.module.split('.')[-1]}`"
            lines.append(f"| {name} | {s.total} | {checked} | {st['killed']} | {st['timeout']} | {st['survived']} | "
                         f"{st['no tests']} | {other} | {s.caught}/{checked} ({_pct(s.caught, checked)}) | "
                         f"{s.equivalent} | {s.caught}/{real} ({_pct(s.caught, real)}) |")
        others = Counter()
        for s in rows:
            others.update({k: v for k, v in s.statuses.items() if k not in ("killed", "timeout", "survived",
                                                                            "no tests", "not checked")})
        if others:
            lines += ["", "Other: " + ", ".join(f"{v} {k}" for k, v in sorted(others.items())) + "."]
        lines.append("")
        skipped = not_mutated_functions(pkg)
        if skipped:
            lines += ["Functions with no mutants (read from the source): " + "; ".join(skipped) + ".", ""]
        pkg_survivors = [m for m in survivors if m.module.split(".")[1] == pkg]
        eq = [m for m in pkg_survivors if m.key in judged]
        open_ = [m for m in pkg_survivors if m.key not in judged]
        lines += [f"### Surviving mutants judged equivalent ({len(eq)})", ""]
        lines += [f"- `{m.key}` ({m.status}): {judged[m.key]}" for m in eq] or ["None."]
        lines += ["", f"### Surviving mutants not judged equivalent ({len(open_)})", ""]
        lines += [f"- `{m.key}` ({m.status})" for m in open_] or ["None."]
        lines.append("")
    seen = {m.key for m in survivors}
    stale = [k for k in judged if k not in seen and any(k.startswith(f"coupled_ds_ros.{p}.") for p in packages)]
    if stale:
        lines += ["## Entries of test/mutation_equivalent.toml that matched no survivor", "",
                  *[f"- `{k}`" for k in stale], ""]
    out_path.write_text("\n".join(lines), encoding="utf-8")
    return scores, survivors


def _pct(a: int, b: int) -> str:
    return f"{100.0 * a / b:.1f} %" if b else "–"


RUNS_FILE = ROOT / "mutants" / "mutation_runs.json"  # what each `mutmut run` of this script covered
SNAPSHOT_FILE = ROOT / "mutants" / "checked_sources.json"  # source hashes the verdicts belong to


def source_hashes(package: str) -> dict[str, str]:
    return {str(p.relative_to(ROOT)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted((ROOT / "coupled_ds_ros" / package).rglob("*.py"))}


def incremental_names(package: str, results: list[Mutant]) -> tuple[list[str], list[str]]:
    """What a ``--keep`` run re-runs: every mutant of a file changed since its verdicts (its old mutants and
    verdicts are deleted first), and in the other files every mutant not caught. (names, changed files)."""
    old = json.loads(SNAPSHOT_FILE.read_text()) if SNAPSHOT_FILE.exists() else {}
    changed = [path for path, digest in source_hashes(package).items() if old.get(path) != digest]
    for path in changed:
        for stale in (ROOT / "mutants" / path, ROOT / "mutants" / (path + ".meta")):
            stale.unlink(missing_ok=True)
    changed_modules = {path[:-3].replace("/", ".").removesuffix(".__init__") for path in changed}
    names = [f"{module}.*" for module in sorted(changed_modules)]
    names += [m.name for m in results if m.module.split(".")[1:2] == [package] and m.module not in changed_modules
              and m.status not in CAUGHT]
    return names, changed


def run_package(package: str, names: list[str], deadline: datetime.datetime | None, jobs: int = 1) -> dict:
    """One ``mutmut run`` (``jobs`` workers, nice 15); stopped at ``deadline`` (UTC) if given. What it covered."""
    env = dict(os.environ)
    env.pop(MODEL_ENV, None)
    prefix = ""
    if package == "control":  # core/ is not mutated in this run: the fit cannot change, fit it once
        env[MODEL_ENV] = str(fit_default_model())
        prefix = f"{MODEL_ENV}={Path(env[MODEL_ENV]).relative_to(ROOT)} "
    shown = " ".join(f"'{n}'" for n in names[:3]) + (f" … ({len(names)} names)" if len(names) > 3 else "")
    record = {"package": package, "command": f"{prefix}nice -n 15 python -m mutmut run --max-children {jobs} {shown}",
              "commit": git("rev-parse", "--short", "HEAD"), "started": _now(), "stopped_at_deadline": False,
              "NUMBA_DISABLE_JIT": env.get("NUMBA_DISABLE_JIT", "")}
    print("mutation:", record["command"], flush=True)
    snapshot = json.loads(SNAPSHOT_FILE.read_text()) if SNAPSHOT_FILE.exists() else {}
    snapshot.update(source_hashes(package))
    (ROOT / "mutants").mkdir(exist_ok=True)
    SNAPSHOT_FILE.write_text(json.dumps(snapshot, indent=1))
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "mutmut", "run", "--max-children", str(jobs), *names], cwd=ROOT,
                            env=env, preexec_fn=lambda: os.nice(15))
    def stop() -> None:
        proc.terminate()  # every verdict so far is saved (mutmut writes each as it comes; SIGINT may be ignored)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(30)

    def by_hand(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, by_hand)  # `kill` of this script: stop mutmut, record the run

    try:
        while proc.poll() is None:
            if deadline is not None and datetime.datetime.now(datetime.UTC) >= deadline:
                record["stopped_at_deadline"] = True
                stop()
                break
            time.sleep(1.0)
    except KeyboardInterrupt:  # stopped by hand (Ctrl-C, kill): record what it covered all the same
        record["stopped_by_hand"] = True
        stop()
    record["minutes"] = round((time.monotonic() - t0) / 60.0, 1)
    record["finished"] = _now()
    if proc.returncode not in (0, None) and not (record["stopped_at_deadline"] or record.get("stopped_by_hand")):
        raise SystemExit(f"mutmut run for {package}/ exited {proc.returncode}")
    return record


def _now() -> str:
    return f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", choices=PACKAGES, default=list(PACKAGES))
    ap.add_argument("--keep", action="store_true",
                    help="reuse mutants/: re-run the changed files' mutants and every mutant not caught")
    ap.add_argument("--report-only", action="store_true", help="write the document from the results on disk")
    ap.add_argument("--jobs", type=int, default=1, help="mutmut workers (default 1: the machine is shared; the "
                    "fake-clock tests have no timing bounds, so 2 on an otherwise idle 2-core machine is safe)")
    ap.add_argument("--deadline", help="HH:MM (UTC, today): stop mutmut then and report what it checked")
    ap.add_argument("--modules", nargs="+", help="only these modules of the package(s), e.g. quaternion frames")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "testing.md")
    args = ap.parse_args()
    try:
        importlib.metadata.version("mutmut")
    except importlib.metadata.PackageNotFoundError:
        raise SystemExit("mutmut is not installed: `make setup` installs requirements-dev.txt") from None
    deadline = None
    if args.deadline:
        hh, mm = (int(x) for x in args.deadline.split(":"))
        deadline = datetime.datetime.now(datetime.UTC).replace(hour=hh, minute=mm, second=0, microsecond=0)
    if not args.report_only:
        if not args.keep and not args.modules:
            shutil.rmtree(ROOT / "mutants", ignore_errors=True)
        runs = json.loads(RUNS_FILE.read_text()) if (args.keep or args.modules) and RUNS_FILE.exists() else []
        for pkg in args.only:
            if args.keep and SNAPSHOT_FILE.exists():
                names, changed = incremental_names(pkg, read_results())
                mode = (f"incremental: the mutants of {len(changed)} changed file(s) and every mutant not caught "
                        "before; caught verdicts of unchanged files kept")
            elif args.modules:
                names, changed = [f"coupled_ds_ros.{pkg}.{m}.*" for m in args.modules], []
                mode = f"every mutant of {', '.join(args.modules)}"
            else:
                names, changed, mode = [f"coupled_ds_ros.{pkg}.*"], [], "every mutant"
            if not names:
                continue
            record = run_package(pkg, names, deadline, args.jobs)
            record["mode"], record["changed_files"] = mode, changed
            runs.append(record)
            (ROOT / "mutants").mkdir(exist_ok=True)
            RUNS_FILE.write_text(json.dumps(runs, indent=1))
            if record["stopped_at_deadline"] or record.get("stopped_by_hand"):
                break
    runs = json.loads(RUNS_FILE.read_text()) if RUNS_FILE.exists() else []
    scores, survivors = write_report(args.out, read_results(), runs, args.only)
    for pkg in args.only:
        rows = [s for s in scores.values() if s.module.split(".")[1] == pkg]
        caught, total = sum(s.caught for s in rows), sum(s.total for s in rows)
        print(f"{pkg}/: {caught}/{total} caught ({_pct(caught, total)})")
    for m in survivors:
        print(f"  {m.status}: {m.key}")
    print(f"wrote {args.out.relative_to(ROOT) if args.out.is_relative_to(ROOT) else args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
