"""The receiving half: the remote participants' avatars, from this viewer's viewpoint.

`session` decodes and counts what arrives; `animation` (pure, clock injected) moves lids and
eyes; `scene` decides what to draw where; `viewpoint` and `stereo` make the off-axis frusta;
`render` (the only moderngl code) draws; `window` and `outputs` show or write the frames; `keys`
says what a window's keys do; `status` and `overlay` word where each peer stands and lay it out
as the panel `render` blends over the frame; `loop` (ReceiverLoop) runs them all: subscriptions
→ session → scene → renderer → window and sinks."""
