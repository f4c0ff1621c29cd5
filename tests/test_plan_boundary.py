"""Structure: only ``gcs_planner/plan/`` knows a plan directory's layout and ``plan.json``'s keys,
and the service's daemon speaks MAVLink only through ``gcs_planner.link``."""

from __future__ import annotations

import ast
from pathlib import Path

import gcs_planner
from gcs_planner.plan import layout

PACKAGE = Path(gcs_planner.__file__).parent
PLAN_PACKAGE = PACKAGE / "plan"

#: the directory's file names (what ``plan/layout.py`` names)
LAYOUT_NAMES = {layout.PLAN_JSON, layout.TRAJECTORY_CSV, layout.PATH_GEOJSON,
                layout.MISSION_PLAN, layout.MISSION_WAYPOINTS, layout.MISSION_KML,
                layout.PLAN_PNG, layout.STATES_PNG}
#: plan.json keys that exist nowhere but in plan.json
PLAN_JSON_KEYS = {"lower_bound_s", "lower_bound_free_s", "corridor_bound_s",
                  "exact_shortest_length_m", "seed_clearance_shortest_length_m",
                  "seed_clearance_shortest_s", "gap_to_lower_bound", "gap_to_corridor_bound",
                  "schema_version", "obstacles_count", "mesh_build_s",
                  "retimed_objective_s", "corridor_triangles", "seed_max_speed_radius",
                  "dynamically_feasible", "worst_violation", "fence_polygons"}


def _modules(outside: Path | None = None):
    for path in sorted(PACKAGE.rglob("*.py")):
        if outside is not None and outside in path.parents:
            continue
        yield path, ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def _docstring_nodes(tree: ast.AST) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = getattr(node, "body", [])
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                out.add(id(body[0].value))
    return out


def _layout_hits(tree: ast.AST) -> list[tuple[int, str]]:
    docs = _docstring_nodes(tree)
    return [(n.lineno, n.value) for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs
            and n.value in LAYOUT_NAMES]


def _key_hits(tree: ast.AST) -> list[tuple[int, str]]:
    hits = []
    for node in ast.walk(tree):
        key = None
        if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant):
            key = node.slice.value
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr == "get" and node.args and isinstance(node.args[0], ast.Constant)):
            key = node.args[0].value
        if key in PLAN_JSON_KEYS:
            hits.append((node.lineno, key))
    return hits


def test_no_module_outside_plan_names_the_plan_directory_files():
    found = [f"{path.relative_to(PACKAGE.parent)}:{line}: {name!r}"
             for path, tree in _modules(outside=PLAN_PACKAGE) for line, name in _layout_hits(tree)]
    assert not found, "plan directory layout outside gcs_planner/plan/:\n" + "\n".join(found)


def test_no_module_outside_plan_reads_plan_json_keys():
    found = [f"{path.relative_to(PACKAGE.parent)}:{line}: {key!r}"
             for path, tree in _modules(outside=PLAN_PACKAGE) for line, key in _key_hits(tree)]
    assert not found, "plan.json keys read outside gcs_planner/plan/:\n" + "\n".join(found)


def test_the_checks_catch_an_old_style_reader():
    src = ('"""Reads plan.json."""\nimport json\n'
           'd = json.loads(open(p / "plan.json").read())\n'
           'x = d["lower_bound_s"]\ny = d.get("seed", {}).get("corridor_triangles")\n')
    tree = ast.parse(src)
    assert _layout_hits(tree) == [(3, "plan.json")]  # the docstring does not count
    assert _key_hits(tree) == [(4, "lower_bound_s"), (5, "corridor_triangles")]


def test_the_plan_package_itself_is_seen_by_the_checks():
    hits = [h for path, tree in _modules() if PLAN_PACKAGE in path.parents
            for h in _layout_hits(tree)]
    assert {name for _, name in hits} == LAYOUT_NAMES


def _daemon_imports():
    """``(where, module)`` of every import in ``service/daemon/``."""
    for path, tree in _modules():
        if PACKAGE / "service" / "daemon" not in path.parents:
            continue
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for n in names:
                yield f"{path.relative_to(PACKAGE.parent)}:{node.lineno}", n


def test_the_daemon_imports_nothing_from_pymavlink():
    found = [f"{where}: {n}" for where, n in _daemon_imports()
             if n == "pymavlink" or n.startswith("pymavlink.")]
    assert not found, "service/daemon/ imports pymavlink:\n" + "\n".join(found)


#: the link layer's protocol internals: the daemon talks to vehicles through a VehicleSession
#: (link/session, link/fleet) and the flows built on it, never a second link layer of its own
LINK_INTERNALS = ("gcs_planner.link.dialect", "gcs_planner.link.pymavlink_transport",
                  "gcs_planner.link.mission_client", "gcs_planner.link.receive",
                  "gcs_planner.link.transport", "gcs_planner.link.memory")


def test_the_daemon_is_not_a_second_link_layer():
    found = [f"{where}: {n}" for where, n in _daemon_imports() if n in LINK_INTERNALS]
    assert not found, "service/daemon/ uses link internals:\n" + "\n".join(found)
    # the copies issue 14 listed are gone: one tlog writer, one heartbeat, one detection
    daemon_dir = PACKAGE / "service" / "daemon"
    assert not (daemon_dir / "vehicles.py").exists()
    assert not (daemon_dir / "web" / "preflight.py").exists()
    text = "\n".join(p.read_text(encoding="utf-8") for p in daemon_dir.rglob("*.py"))
    for copy in ("heartbeat_encode", "MAV_AUTOPILOT_", "MAV_TYPE_", "struct.pack(\">Q\"",
                 "upload_verified(", "def _upload("):
        assert copy not in text, f"service/daemon/ again holds {copy!r}"
