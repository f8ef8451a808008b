"""Build every SUMO network in networks/ from its plain-XML sources with netconvert.

networks/NAME.nod.xml + networks/NAME.edg.xml -> networks/NAME.net.xml (committed beside them).
Run:  python scripts/build_networks.py
"""

from __future__ import annotations

from pathlib import Path

from postcrash.sumo.host import netconvert

NETWORKS = Path(__file__).resolve().parent.parent / "networks"


def main() -> None:
    for nodes in sorted(NETWORKS.glob("*.nod.xml")):
        name = nodes.name.removesuffix(".nod.xml")
        edges = NETWORKS / f"{name}.edg.xml"
        output = NETWORKS / f"{name}.net.xml"
        netconvert(nodes, edges, output)
        print(f"{output.relative_to(NETWORKS.parent)}: built from {nodes.name}, {edges.name}")


if __name__ == "__main__":
    main()
