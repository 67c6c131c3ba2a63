"""Process settings for the sender's frame loop, applied once after start-up (`settle`).

The cyclic garbage collector, when it collects its oldest generation, walks every tracked object
the process holds — after start-up ~70 k of them (the models' wrappers, OpenCV's, numpy's and
OpenVINO's modules, the layout), none of which will ever be garbage: a pause of several
milliseconds (5.6 ms seen on VM B) on whichever frame triggers it, a frame that lands in the p99.
`gc.freeze()` once start-up is over moves them into the permanent generation, out of its reach;
the frames' own short-lived objects are still collected as before.
"""

from __future__ import annotations

import gc


def settle() -> None:
    """Once the models are loaded, before the first frame: collect what start-up left behind and
    freeze the survivors out of the collector's reach (the module docstring)."""
    gc.collect()
    gc.freeze()
