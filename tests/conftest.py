import os

# offscreen rendering on CPU (Mesa llvmpipe) and no Hub access, as in CI
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
os.environ.setdefault("HF_HUB_OFFLINE", "1")


import pytest  # noqa: E402


@pytest.fixture(scope="session")
def tiny_toolhit(tmp_path_factory):
    """A real 2-episode ToolHit dataset (book, setting 1, 32x32 images) built by forge-build-sim."""
    from forge_datasets.build_sim import SimBuilder

    root = tmp_path_factory.mktemp("tiny") / "toolhit_tiny"
    b = SimBuilder(["book"], [1], 2, root, "local/toolhit_tiny", image_size=32)
    b.plan()
    b.assemble()
    return root
