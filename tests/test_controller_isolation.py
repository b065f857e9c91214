"""Controllers see measurements and references only: they never import or touch MuJoCo."""
import ast
import pathlib
import subprocess
import sys

CONTROLLERS = pathlib.Path(__file__).resolve().parent.parent / "controllers"
FORBIDDEN = ("mujoco", "dm_control", "testbed.plants.quadrotor", "testbed.plants.quadrotor_mjcf",
             "testbed.plants.wing", "testbed.loop", "testbed.plants.mujoco_callbacks")
ALLOWED_PLANT_MODULES = ("testbed.plants.quadrotor_params", "testbed.plants.quadrotor_model",
                         "testbed.plants.wing_params", "testbed.plants.wing_model")


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


def test_no_controller_module_imports_mujoco_or_a_plant():
    offenders = []
    for path in CONTROLLERS.rglob("*.py"):
        for name in _imports(path):
            if name in ALLOWED_PLANT_MODULES:
                continue
            if any(name == f or name.startswith(f + ".") for f in FORBIDDEN):
                offenders.append(f"{path.relative_to(CONTROLLERS.parent)} imports {name}")
    assert not offenders, offenders


def test_controllers_import_with_mujoco_unavailable():
    code = ("import sys; sys.modules['mujoco'] = None; sys.modules['dm_control'] = None\n"
            "import pkgutil, importlib, controllers\n"
            "for m in pkgutil.walk_packages(controllers.__path__, 'controllers.'):\n"
            "    importlib.import_module(m.name)\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
