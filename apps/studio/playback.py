"""Playback from frames held in the browser: each frame sent once, played by showing it.

viser's client draws what the server sends and plays nothing by itself (a
glTF's own animation runs free, out of step with the frame slider, pause
and the sources), so streaming an animation sends every frame's vertices
every frame: 3.9 MB/s at 6,000 triangles, more with a larger mesh. A
:class:`HeldFrames` sends each frame once, the first time it is shown, as
a scene node of its own, and plays by making one node visible and the one
shown before hidden: two messages of a few dozen bytes a frame, whatever
the mesh. The frames stay in the browser until the animation they belong
to is replaced (:meth:`HeldFrames.holds` says whether it is the same one).

The cost is memory: every frame keeps its own copy of the faces, since
viser's meshes share no geometry (see the README's studio section for the
Elephant's figures).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Any

import numpy as np


def same_array(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    """Whether two arrays are one and the same or equal in shape and values (an edit
    that recomputed to the same animation keeps its frames in the browser)."""
    if a is None or b is None:
        return a is b
    return a is b or (a.shape == b.shape and bool(np.array_equal(a, b)))


class HeldFrames:
    """An animation held in the browser: one hidden scene node per frame shown so far.

    Parameters
    ----------
    scene : a viser scene API (the server's, shared by every tab, or a client's)
    name : the scene node under which the frames are drawn
    draw : ``draw(node, key)`` adds what frame ``key`` shows under the node
        named ``node`` and returns it (kept for :meth:`drawn`)
    made_of : what the frames are drawn from (arrays; see :meth:`holds`)
    position : where the animation is drawn
    """

    def __init__(self, scene: Any, name: str, draw: Callable[[str, Hashable], Any],
                 made_of: tuple[np.ndarray | None, ...],
                 position: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.scene = scene
        self.name = name
        self.draw = draw
        self.made_of = made_of
        self.root = scene.add_frame(name, show_axes=False, position=position)
        self.nodes: dict[Hashable, tuple[Any, Any]] = {}
        self.shown: Hashable | None = None

    def holds(self, made_of: tuple[np.ndarray | None, ...]) -> bool:
        """Whether these frames are drawn from the same arrays (then they can stay)."""
        return len(made_of) == len(self.made_of) and all(
            same_array(a, b) for a, b in zip(made_of, self.made_of))

    def show(self, key: Hashable) -> None:
        """Show frame ``key`` (a frame number, or a name such as ``"rest"``), sending it
        the first time, and hide the one shown."""
        if key not in self.nodes:
            node = f"{self.name}/{key}"
            # The new frame is drawn before the old one is hidden, so that nothing blinks.
            group = self.scene.add_frame(node, show_axes=False)
            self.nodes[key] = (group, self.draw(node, key))
        elif not self.nodes[key][0].visible:
            self.nodes[key][0].visible = True
        if self.shown is not None and self.shown != key:
            self.nodes[self.shown][0].visible = False
        self.shown = key

    def drawn(self, key: Hashable | None = None) -> Any:
        """What ``draw`` returned for a frame (by default the one shown)."""
        return self.nodes[self.shown if key is None else key][1]

    def move_to(self, position: np.ndarray) -> None:
        """Draw the animation elsewhere (a row of sources rearranged): one small message."""
        self.root.position = tuple(float(x) for x in position)

    def remove(self) -> None:
        """Take every frame out of the scene (and the browser's memory)."""
        self.root.remove()
        self.nodes = {}
        self.shown = None
