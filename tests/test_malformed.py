"""Property-based: malformed scenes always end in the one-line SceneError, never another exception."""

import copy
import warnings

from hypothesis import HealthCheck, given, settings, strategies as st

from crowdfv.desired import scene_distance
from crowdfv.grid import build_grid, initial_density
from crowdfv.scene import SceneError, load_scene, parse_scene
from tests.test_scene import BASE

VALID = {
    "domain": {"bounds": [0.0, 0.0, 4.0, 2.0], "cell": 0.25,
               "wall": [{"rect": [1.5, 0.0, 2.0, 1.0]}],
               "exit": [{"rect": [3.75, 0.5, 4.0, 1.5]}]},
    "crowd": {"max_density": 5.0, "speed": 1.3, "group": [{"rect": [0.0, 0.0, 1.5, 2.0], "density": 2.0}]},
    "desired": {},
    "run": {"t_end": 1.0, "cfl": 0.5, "scheme": "upwind", "output_every": 0.5},
}

JUNK = st.one_of(
    st.none(), st.booleans(), st.integers(-10, 10), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=6), st.lists(st.floats(-5, 5), max_size=5), st.dictionaries(st.text(max_size=4), st.integers(),
                                                                                  max_size=2),
    st.just([[0, 0], [1, 1], [1, 0], [0, 1]]), st.just([1e300, 1e300, -1e300, 1]),
)


def _paths(obj, prefix=()):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


def _set(obj, path, value, *, delete=False):
    for p in path[:-1]:
        obj = obj[p]
    if delete:
        if isinstance(obj, dict):
            del obj[path[-1]]
        else:
            obj.pop(path[-1])
    else:
        obj[path[-1]] = value


def _pipeline(data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the empty-crowd warning is allowed
        scene = parse_scene(data)
        grid = build_grid(scene)
        initial_density(scene, grid)
        scene_distance(scene, grid)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_mutated_scenes_fail_only_with_scene_errors(data):
    scene = copy.deepcopy(VALID)
    for _ in range(data.draw(st.integers(1, 3))):
        paths = list(_paths(scene))
        path = data.draw(st.sampled_from(paths))
        how = data.draw(st.sampled_from(["junk", "delete", "unknown"]))
        try:
            if how == "junk":
                _set(scene, path, copy.deepcopy(data.draw(JUNK)))
            elif how == "delete":
                _set(scene, path, None, delete=True)
            else:
                target = scene
                for p in path[:-1]:
                    target = target[p]
                if isinstance(target, dict):
                    target[data.draw(st.text(min_size=1, max_size=5))] = 1
        except (TypeError, KeyError, IndexError):
            pass  # the path went away with an earlier mutation
    try:
        _pipeline(scene)
    except SceneError as err:
        msg = str(err)
        assert "\n" not in msg and msg.startswith("<dict>: ") and len(msg) < 400


@settings(max_examples=150, deadline=None)
@given(cut=st.integers(0, 400), garbage=st.text(max_size=5))
def test_garbled_files_fail_only_with_scene_errors(tmp_path_factory, cut, garbage):
    text = BASE  # the valid scene file of test_scene
    cut = min(cut, len(text))
    path = tmp_path_factory.mktemp("g") / "scene.toml"
    path.write_text(text[:cut] + garbage + text[cut:], encoding="utf-8")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            scene = load_scene(path)
            grid = build_grid(scene)
            initial_density(scene, grid)
            scene_distance(scene, grid)
    except SceneError as err:
        assert "\n" not in str(err) and str(err).startswith(str(path))
