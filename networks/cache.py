"""Networks generated on demand: other cell lengths, and B copies of a level side by side.

The shipped files (:mod:`networks.files`) are for 10 m cells. Any other cell
length is generated once into a per-user cache folder and reused; so is the
network of B copies of a level that one SUMO simulation runs for a batch of B
envs (ids prefixed ``c<b>_``, copies :data:`COPY_GAP_M` apart, so cars of
different envs never meet). Every cached folder is keyed by the generator's code
(:func:`generator_version`), so a change to the generator rebuilds it, and each
is built beside its final place and renamed in one step: a reader sees all of
its files or none.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

from networks.files import network_files
from networks.generate import Plan, build, plan, run_netconvert, write_plain
from networks.tracks import load_tracks, read_cells_root

COPY_GAP_M = 50.0  # free space between two copies of the network


def generator_version() -> str:
    """A short hash of the network generator's code: cached networks of another version are not reused."""
    digest = hashlib.sha1()
    here = Path(__file__).parent
    for name in ("generate.py", "tracks.py"):
        digest.update((here / name).read_bytes())
    return digest.hexdigest()[:12]


def cache_root() -> Path:
    """The per-user folder of generated networks."""
    return Path(tempfile.gettempdir()) / f"imanet-sumo-networks-{os.getuid()}"


def _publish(build_into, target: Path) -> None:
    """Build a folder with ``build_into(tmp)`` beside ``target`` and rename it into place."""
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=target.parent))
    try:
        build_into(tmp)
        try:
            os.replace(tmp, target)
        except OSError:
            if not target.is_dir():  # not a concurrent build of the same files
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def cells_file_length(cells_file: str | os.PathLike) -> float:
    """The cell length (m) a ``.cells.xml`` file was built for."""
    return float(read_cells_root(cells_file).get("cellLength"))


def generated_dir(level: str, cell_length: float) -> Path:
    """A folder holding the networks of ``level`` generated for ``cell_length`` (cached)."""
    target = cache_root() / f"L{cell_length:g}-{generator_version()}"
    if not (target / level / f"{level}.cells.xml").is_file():
        _publish(lambda tmp: build(level, tmp, cell_length), target / level)
    return target


def level_files(level: str, cell_length: float, net_dir: str = "") -> dict[str, Path]:
    """The network, routes and cells files of ``level`` at ``cell_length`` metres per cell.

    Args:
        net_dir: a folder holding ``<level>/<level>.*.xml`` (a user's build);
            empty for the shipped networks, or ones generated for ``cell_length``.

    Raises:
        FileNotFoundError: a file of ``net_dir`` is missing.
        ValueError: ``net_dir`` holds networks of another cell length.
    """
    if net_dir:
        files = network_files(level, net_dir)
        length = cells_file_length(files["cells"]) if files["cells"].is_file() else None
        if length is not None and length != cell_length:
            raise ValueError(f"cell_length={cell_length!r}: the networks in net_dir={net_dir!r} "
                             f"are built for {length:g} m")
        return files
    files = network_files(level)
    if cells_file_length(files["cells"]) != cell_length:
        files = network_files(level, generated_dir(level, cell_length))
    return files


def copy_prefix(b: int) -> str:
    """Id prefix of env b's copy of the network."""
    return f"c{b}_"


def copies_network(level: str, net_file: str, route_file: str, cells_file: str,
                   num_envs: int) -> tuple[Path, Path, float]:
    """The network and routes files of ``num_envs`` copies of a level's network (cached).

    Built from the same plan as the original (:func:`networks.generate.plan`) with
    every node, edge and route id prefixed and each copy shifted east; the lane
    lengths of every copy are checked against the original's tracks.

    Returns:
        ``(net_file, route_file, span)``: span = metres between two copies' origins.
    """
    tracks = load_tracks(cells_file)
    base = plan(level, cells_file_length(cells_file))
    span = max(x for _, x, _, _ in base.nodes) + COPY_GAP_M
    # The copies follow the generator's code and the original's files: a change of either rebuilds them.
    source = hashlib.sha1(Path(net_file).read_bytes() + Path(route_file).read_bytes()).hexdigest()[:8]
    target = cache_root() / "copies" / f"{level}-L{base.cell_length:g}-B{num_envs}-{generator_version()}{source}"
    net, rou = target / "copies.net.xml", target / "copies.rou.xml"
    if net.is_file() and rou.is_file():
        return net, rou, span
    prefixes = [copy_prefix(b) for b in range(num_envs)]

    def build_into(tmp: Path) -> None:
        combined = Plan(
            level=level, cell_length=base.cell_length,
            nodes=tuple((p + i, x + k * span, y, t) for k, p in enumerate(prefixes) for i, x, y, t in base.nodes),
            edges=tuple((p + e, p + a, p + z) for p in prefixes for e, a, z in base.edges),
            connections=tuple((p + a, p + z) for p in prefixes for a, z in base.connections),
            route_edges=(),
        )
        run_netconvert(write_plain(combined, tmp), tmp / net.name)
        lengths = {el.get("id"): float(el.get("length")) for el in ET.parse(tmp / net.name).getroot().iter("lane")}
        for p in prefixes:
            for t in tracks:
                for lane, length in zip(t.lanes, t.lane_length):
                    got = lengths.get(":" + p + lane[1:] if lane.startswith(":") else p + lane)
                    if got is None or abs(got - length) > 0.011:
                        raise RuntimeError(f"network copy {p}: lane {lane} is {got} m, the original {length} m")
        original = ET.parse(route_file).getroot()
        routes = ET.Element("routes")
        routes.extend(original.iter("vType"))
        for p in prefixes:
            for r in original.iter("route"):
                ET.SubElement(routes, "route", {"id": p + r.get("id"),
                                                "edges": " ".join(p + e for e in r.get("edges").split())})
        ET.ElementTree(routes).write(tmp / rou.name, encoding="UTF-8", xml_declaration=True)

    _publish(build_into, target)
    return net, rou, span
