"""What the project says about each agent besides its model: the one table of it.

Kept apart from :mod:`imanet_sumo.agents` (which imports torch) so that analysis
can name agents without loading the models.
"""

from __future__ import annotations

from typing import NamedTuple


class AgentInfo(NamedTuple):
    """``display``: the name in tables and figures; ``reward_mode``: the reward it is
    trained on by default (``--reward-mode auto``)."""

    display: str
    reward_mode: str


#: CommNet was trained on the team reward, IMANet and NC on individual rewards (paper 5.1.1).
AGENT_INFO: dict[str, AgentInfo] = {
    "nc": AgentInfo("NC", "individual"),
    "commnet": AgentInfo("CommNet", "team"),
    "imanet": AgentInfo("IMANet", "individual"),
}
