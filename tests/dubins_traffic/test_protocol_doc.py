"""The Dubins-traffic section of docs/protocol.md: every key documented, every example decodes."""

from __future__ import annotations

import json
import re

from fmrc.bus import decode
from fmrc.domains.dubins_traffic.generator import ProblemInstance
from fmrc.domains.dubins_traffic.protocol import INSTANCE, PROTOCOL
from fmrc.msgs import ProblemInstanceJSON

from ..conftest import REPO

DOC = (REPO / "docs" / "protocol.md").read_text()
SECTION = DOC[DOC.index("\n## Dubins traffic\n"):]


def _examples_after(heading: str) -> list[str]:
    start = SECTION.index(heading)
    nxt = SECTION.find("\n### ", start + 1)
    return re.findall(r"```json\n(.*?)```", SECTION[start: nxt if nxt > 0 else None], flags=re.S)


def test_every_key_has_a_section_whose_examples_decode_with_the_real_types():
    for key, _kind, msg_type, reply_type, _ in PROTOCOL:
        heading = f"### `{key}` — {msg_type.__name__}"
        assert heading in SECTION, f"docs/protocol.md lacks a section {heading!r}"
        examples = _examples_after(heading)
        assert examples, f"no JSON example for {key}"
        decode(examples[0], msg_type)
        if reply_type is not None:
            assert len(examples) >= 2, f"no reply example for {key}"
            decode(examples[1], reply_type)


def test_the_instance_example_is_a_valid_instance_with_spawn_poses():
    msg = decode(_examples_after(f"### `{INSTANCE}`")[0], ProblemInstanceJSON)
    inst = ProblemInstance.from_dict(json.loads(msg.problemjson))
    assert set(inst.spawn) == {"ego"} | {a.name for a in inst.e_agents}
