"""docs/protocol.md is a contract: every key of every domain is documented in its domain's
section, and every example decodes with the real message types."""

from __future__ import annotations

import importlib
import json
import re

import pytest

from fmrc.bus import decode
from fmrc.cli import DOMAIN_APPS
from fmrc.msgs import ProblemInstanceJSON

from .conftest import REPO

DOC = (REPO / "docs" / "protocol.md").read_text()
SECTION_TITLES = {"integrator_chains": "Integrator chains", "dubins_traffic": "Dubins traffic"}


def section(domain: str) -> str:
    """The text of one domain's ``## ...`` section."""
    start = DOC.index(f"\n## {SECTION_TITLES[domain]}\n")
    end = DOC.find("\n## ", start + 1)
    return DOC[start: end if end > 0 else None]


def examples_after(text: str, heading: str) -> list[str]:
    start = text.index(heading)
    nxt = text.find("\n### ", start + 1)
    return re.findall(r"```json\n(.*?)```", text[start: nxt if nxt > 0 else None], flags=re.S)


@pytest.mark.parametrize("module", DOMAIN_APPS)
def test_every_key_has_a_section_whose_examples_decode_with_the_real_types(module):
    app = importlib.import_module(module)
    text = section(app.DOMAIN)
    for key, _kind, msg_type, reply_type, _ in app.PROTOCOL:
        heading = f"### `{key}` — {msg_type.__name__}"
        assert heading in text, f"the {app.DOMAIN} section of docs/protocol.md lacks {heading!r}"
        examples = examples_after(text, heading)
        assert examples, f"no JSON example for {key}"
        decode(examples[0], msg_type)
        if reply_type is not None:
            assert len(examples) >= 2, f"no reply example for {key}"
            decode(examples[1], reply_type)


def test_the_integrator_chains_instance_example_is_a_valid_instance():
    from fmrc.domains.integrator_chains.instance import ProblemInstance

    text = section("integrator_chains")
    msg = decode(examples_after(text, "### `dynamaestro/probleminstance_JSON`")[0], ProblemInstanceJSON)
    inst = ProblemInstance.from_json(msg.problemjson)
    assert (inst.n, inst.m) == (1, 2)


def test_the_dubins_instance_example_is_a_valid_instance_with_spawn_poses():
    from fmrc.domains.dubins_traffic.generator import ProblemInstance

    text = section("dubins_traffic")
    msg = decode(examples_after(text, "### `dubins_traffic_maestro/probleminstance_JSON`")[0], ProblemInstanceJSON)
    inst = ProblemInstance.from_dict(json.loads(msg.problemjson))
    assert set(inst.spawn) == {"ego"} | {a.name for a in inst.e_agents}
