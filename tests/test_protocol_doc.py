"""docs/protocol.md is a contract: every key of every domain is documented in its domain's
section, and every example decodes with the real message types."""

from __future__ import annotations

import json
import re

import pytest

from fmrc.bus import decode
from fmrc.domains import registry
from fmrc.domains.spec import protocol_table
from fmrc.msgs import ProblemInstanceJSON

from .conftest import REPO

DOC = (REPO / "docs" / "protocol.md").read_text()
DOMAINS = registry.domains()


def section(name: str) -> str:
    """The text of one domain's ``## <title>`` section."""
    start = DOC.index(f"\n## {registry.find(name).title}\n")
    end = DOC.find("\n## ", start + 1)
    return DOC[start: end if end > 0 else None]


def examples_after(text: str, heading: str) -> list[str]:
    start = text.index(heading)
    nxt = text.find("\n### ", start + 1)
    return re.findall(r"```json\n(.*?)```", text[start: nxt if nxt > 0 else None], flags=re.S)


def test_every_domain_is_found():
    assert len(DOMAINS) >= 2 and not registry.broken(), registry.broken()


@pytest.mark.parametrize("domain", DOMAINS, ids=lambda d: d.name)
def test_every_key_has_a_section_whose_examples_decode_with_the_real_types(domain):
    text = section(domain.name)
    for entry in domain.protocol:
        heading = f"### `{entry.key}` — {entry.message.__name__}"
        assert heading in text, f"the {domain.name} section of docs/protocol.md lacks {heading!r}"
        examples = examples_after(text, heading)
        assert examples, f"no JSON example for {entry.key}"
        decode(examples[0], entry.message)
        if entry.reply is not None:
            assert len(examples) >= 2, f"no reply example for {entry.key}"
            decode(examples[1], entry.reply)


@pytest.mark.parametrize("domain", DOMAINS, ids=lambda d: d.name)
def test_each_domain_section_opens_with_the_table_generated_from_its_protocol(domain):
    table = protocol_table(domain.protocol)
    assert table in section(domain.name), (
        f"the {domain.title} section of docs/protocol.md must contain this table (from its PROTOCOL):\n{table}")


def test_the_integrator_chains_instance_example_is_a_valid_instance():
    from fmrc.domains.integrator_chains.instance import ProblemInstance

    text = section("integrator_chains")
    msg = decode(examples_after(text, "### `dynamaestro/probleminstance_JSON`")[0], ProblemInstanceJSON)
    inst = ProblemInstance.from_json(msg.problemjson)
    assert (inst.n, inst.m) == (1, 2)


def test_the_dubins_instance_example_is_a_valid_instance_with_spawn_poses():
    from fmrc.domains.dubins_traffic.instance import ProblemInstance

    text = section("dubins_traffic")
    msg = decode(examples_after(text, "### `dubins_traffic_maestro/probleminstance_JSON`")[0], ProblemInstanceJSON)
    inst = ProblemInstance.from_dict(json.loads(msg.problemjson))
    assert set(inst.spawn) == {"ego"} | {a.name for a in inst.e_agents}
