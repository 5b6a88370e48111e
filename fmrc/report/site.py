"""The site: inputs grouped by domain and by team/controller, page rendering, the whole build."""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec

from .. import __version__
from ..config import ConfigError
from ..results import load
from .build import Builder, Job, code_hash, digest, write_bytes

HERE = Path(__file__).resolve().parent
TEMPLATES = HERE / "templates"
STYLE = HERE / "static" / "style.css"


@dataclass
class ResultsFile:
    spec: str  # as given on the command line
    path: Path
    data: dict
    sha: str  # of the file's bytes
    trial_sha: list[str]  # of each trial's JSON
    position: int  # on the command line
    copy: str = ""  # its copy in the site


@dataclass
class Controller:
    """One team/controller of a domain: the results files labelled with it, in command-line order."""

    domain: str
    team: str
    controller: str
    files: list[ResultsFile] = field(default_factory=list)
    dir: str = ""  # relative to the site

    @property
    def page(self) -> str:
        return f"{self.dir}/index.html"

    def trial_page(self, f: int, k: int) -> str:
        return f"{self.dir}/{self.trial_stem(f, k)}.html"

    def trial_stem(self, f: int, k: int) -> str:
        return f"trial-{k}" if len(self.files) == 1 else f"file{f}-trial-{k}"

    def label_spec(self, f: ResultsFile) -> str:
        return f"{self.team}/{self.controller}={f.path}"


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-.") or "x"


def domain_of(data: dict) -> str:
    # as `fmrc score` decides it: the reference's files name no domain and are integrator chains
    return (data.get("trialconf") or {}).get("problem_domain", "integrator_chains")


def collect(specs: list[str]) -> dict[str, list[Controller]]:
    """Read the results files (``TEAM/CONTROLLER=FILE`` or ``FILE``) into controllers per domain."""
    from ..domains.integrator_chains.score import parse_label

    out: dict[str, dict[tuple[str, str], Controller]] = {}
    for position, spec in enumerate(specs):
        team, controller, path = parse_label(spec)
        data = load(path)
        raw = path.read_bytes()
        team = team or str(data.get("team") or path.stem)
        controller = controller or str(data.get("controller") or path.stem)
        domain = domain_of(data)
        f = ResultsFile(spec, path, data, digest(raw), [digest(msgspec.json.encode(t)) for t in data["trials"]],
                        position)
        ctl = out.setdefault(domain, {}).setdefault((team, controller), Controller(domain, team, controller))
        ctl.files.append(f)
    result: dict[str, list[Controller]] = {}
    for domain, ctls in out.items():
        used: set[str] = set()
        for c in ctls.values():
            base = f"{slug(c.team)}--{slug(c.controller)}"
            name, i = base, 2
            while name.lower() in used:
                name, i = f"{base}-{i}", i + 1
            used.add(name.lower())
            c.dir = f"{domain}/{name}"
            for j, f in enumerate(c.files):
                f.copy = f"{c.dir}/results.json" if len(c.files) == 1 else f"{c.dir}/results-{j}.json"
        result[domain] = list(ctls.values())
    return result


def rules_for(domain: str, rules: list[str]) -> Path | None:
    """``--rules FILE`` applies to every domain (as in `fmrc score`), ``--rules DOMAIN=FILE`` to one."""
    chosen = None
    for r in rules:
        name, sep, path = r.partition("=")
        if sep and not Path(r).exists() and re.fullmatch(r"[a-z_]+", name):
            if name == domain:
                chosen = Path(path)
        elif chosen is None:
            chosen = Path(r)
    return chosen


# -- pages ----------------------------------------------------------------------------------
_ENV = None


def _env():
    global _ENV
    if _ENV is None:
        import jinja2

        _ENV = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)), autoescape=True,
                                  undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
                                  keep_trailing_newline=True)
        _ENV.filters["num"] = num
        _ENV.filters["secs"] = lambda v: num(v, 3)
    return _ENV


def num(v: Any, digits: int = 3) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def render_page(site: Path, template: str, context: dict, out: str) -> str:
    depth = out.count("/")
    html = _env().get_template(template).render(root="../" * depth, version=__version__, **context)
    write_bytes(site / out, html.encode())
    return out


def page_job(template: str, context: dict, out: str) -> Job:
    """A page: its key is the template code and the exact context it is rendered from."""
    context = json.loads(json.dumps(context, default=str))  # plain data: hashable, picklable, as rendered
    return Job([out], digest(code_hash("report.templates", "report.site"), template, context), render_page,
               (template, context, out), heavy=False, label=out)


def copy_file(site: Path, src: str, out: str) -> str:
    dest = site / out
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.tmp")
    shutil.copyfile(src, tmp)
    tmp.replace(dest)
    return out


def copy_job(src: Path, sha: str, out: str) -> Job:
    return Job([out], digest("copy", sha), copy_file, (str(src), out), heavy=False, label=out)


def write_json(site: Path, value: Any, out: str) -> str:
    write_bytes(site / out, (json.dumps(value, indent=2, sort_keys=True) + "\n").encode())
    return out


def json_job(value: Any, out: str) -> Job:
    return Job([out], digest("json", value), write_json, (value, out), heavy=False, label=out)


# -- the whole build -----------------------------------------------------------------------
DOMAINS = {
    "integrator_chains": "fmrc.report.ic",
    "dubins_traffic": "fmrc.report.dubins",
}


def build(specs: list[str], out: Path, rules: list[str] | None = None, workers: int | None = None,
          progress: bool = True) -> dict[str, Any]:
    """Write (or bring up to date) the site in ``out``; returns a summary of what was done."""
    import importlib

    groups = collect(specs)
    unknown = sorted(set(groups) - set(DOMAINS))
    if unknown:
        raise ConfigError(f"no report for problem domain(s) {unknown}; known: {sorted(DOMAINS)}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out} exists and is not a directory")
    builder = Builder(out, workers, progress)
    modules = {d: importlib.import_module(DOMAINS[d]) for d in groups}
    rules_paths = {d: rules_for(d, rules or []) for d in groups}
    for d, p in rules_paths.items():
        if p is not None and not p.is_file():
            raise ConfigError(f"cannot read rules file {p}")
        modules[d].check_rules(p)  # before any work: a bad rules file is the user's to fix
    failed: dict[str, str] = {}

    # 1. scores (cached per controller: the exact checker and the oracle are the slow part)
    score_jobs = {d: [modules[d].score_job(c, rules_paths[d]) for c in ctls] for d, ctls in groups.items()}
    res = builder.run([j for js in score_jobs.values() for j in js], "scoring")
    failed.update(res.failed)
    if res.failed:  # without its scores a domain's pages would be wrong: stop here, say why
        builder.finish()
        raise ConfigError("scoring failed:\n" + "\n".join(f"{k}: {v.splitlines()[0]}" for k, v in res.failed.items()))
    views = {d: modules[d].assemble(out, ctls, rules_paths[d]) for d, ctls in groups.items()}

    # 2. pictures, recordings, curves, copies
    assets = [Job(["style.css"], digest(STYLE.read_bytes()), copy_file, (str(STYLE), "style.css"), heavy=False)]
    for d, view in views.items():
        assets += modules[d].asset_jobs(view)
    res = builder.run(assets, "pictures and recordings")
    failed.update(res.failed)

    # 3. pages (told which pictures failed, so that they say so instead of linking nothing)
    pages, sections = [], []
    for d, view in views.items():
        jobs, section = modules[d].page_jobs(view, failed)
        pages += jobs
        sections.append(section)
    inputs = [{"file": f.path.name, "date": f.data.get("date"), "trials": len(f.data["trials"]),
               "domain": d, "results_href": f.copy, "team": c.team, "controller": c.controller}
              for d, ctls in groups.items() for c in ctls for f in c.files]
    pages.append(page_job("index.html", {"title": "Competition report", "sections": sections, "inputs": inputs},
                          "index.html"))
    res = builder.run(pages, "pages")
    failed.update(res.failed)
    written, removed = builder.finish()
    return {"index": out / "index.html", "written": written, "removed": removed, "failed": failed,
            "up_to_date": builder.skipped}
