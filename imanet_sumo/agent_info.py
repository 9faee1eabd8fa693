"""What the project says about each agent besides its model: the one table of it.

Kept apart from :mod:`imanet_sumo.agents` (which imports torch) so that analysis
can name agents without loading the models.
"""

from __future__ import annotations

from typing import NamedTuple


class AgentInfo(NamedTuple):
    """``display``: the name in tables and figures; ``reward_mode``: the reward it is
    trained on by default (``--reward-mode auto``); ``model_defaults``: model options a
    run's config leaves out when they have these values (runs from before they existed)."""

    display: str
    reward_mode: str
    model_defaults: dict = {}


#: CommNet was trained on the team reward, IMANet and NC on individual rewards (paper 5.1.1);
#: the two later baselines on individual rewards, as IC3Net's paper trains both.
AGENT_INFO: dict[str, AgentInfo] = {
    "nc": AgentInfo("NC", "individual"),
    "commnet": AgentInfo("CommNet", "team", {"comm_rounds": 1}),
    "imanet": AgentInfo("IMANet", "individual", {"attention": "dot", "comm_rounds": 1}),
    "ic3net": AgentInfo("IC3Net", "individual", {"comm_rounds": 1}),
    "tarmac": AgentInfo("TarMAC", "individual"),
}
