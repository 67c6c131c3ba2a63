import pytest

from gazelink.models.avatar import build_default_avatar
from gazelink.protocol.layout import load_layout
from gazelink.receiver import scene


@pytest.fixture(scope="module")
def make_renderer():
    """A headless renderer of the default room and avatar, at the size a test module asks for."""
    from gazelink.receiver.render import Renderer

    made = []

    def make(width: int, height: int, samples: int | None = 0) -> Renderer:
        r = Renderer(width, height, scene.scene_meshes(load_layout(), build_default_avatar()), samples=samples)
        made.append(r)
        return r

    yield make
    for r in made:
        r.release()
