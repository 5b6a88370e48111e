"""docs/protocol.md is a contract: every key is documented and every example decodes."""

from __future__ import annotations

import re

from fmrc.bus import decode
from fmrc.domains.integrator_chains.instance import ProblemInstance
from fmrc.domains.integrator_chains.protocol import PROTOCOL

from .conftest import REPO

DOC = (REPO / "docs" / "protocol.md").read_text()


def _examples_after(heading: str) -> list[str]:
    start = DOC.index(heading)
    nxt = DOC.find("\n### ", start + 1)
    section = DOC[start: nxt if nxt > 0 else None]
    return re.findall(r"```json\n(.*?)```", section, flags=re.S)


def test_every_key_has_a_section_whose_examples_decode_with_the_real_types():
    for key, _kind, msg_type, reply_type, _ in PROTOCOL:
        heading = f"### `{key}` — {msg_type.__name__}"
        assert heading in DOC, f"docs/protocol.md lacks a section {heading!r}"
        examples = _examples_after(heading)
        assert examples, f"no JSON example for {key}"
        decode(examples[0], msg_type)
        if reply_type is not None:
            assert len(examples) >= 2, f"no reply example for {key}"
            decode(examples[1], reply_type)


def test_the_instance_example_is_a_valid_instance():
    from fmrc.msgs import ProblemInstanceJSON

    msg = decode(_examples_after("### `dynamaestro/probleminstance_JSON`")[0], ProblemInstanceJSON)
    inst = ProblemInstance.from_json(msg.problemjson)
    assert (inst.n, inst.m) == (1, 2)
