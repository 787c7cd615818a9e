#set probe.depth_mm=30
#set vessels.cca_radius_mm.mean=[1, 2]
#set =3
probe: {}
