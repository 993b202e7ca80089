"""Drawing, in one place.

``colors`` holds the palette of the demo frames and the colour maps of the depth and semantic
sensors; ``topdown`` the top-down map of a house; ``panels`` the frame layout, its panels
(egocentric views, map, instruction text, ERG strip) and their composition into a frame; ``video``
the atomic MP4/GIF/PNG writer; ``plots`` the matplotlib figures (a run's learning curve, the explain
figure of one decision). ``colors`` and ``topdown`` import nothing from tinav but ``tinav.scene``,
so the envs can draw with them; this file imports nothing, so importing one module pulls no other.
"""
