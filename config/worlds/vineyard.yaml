# A vineyard world (polibot_sim.terrain.vineyard.load_world): the simulator's terrain:=vineyard, or
# world:=config/worlds/vineyard.yaml.  Copy it and change what you need; every key is checked (an unknown key, a
# value out of its range: one line naming the key, the value and what was expected).
# The frame: x along the rows (their heads at x = rows.at[0], the foot rows.length further), y across them,
# z up; ENU (x east, y north) at the geodetic origin.  Units: m, % for slopes, deg for angles.
name: vineyard
description: "10 rows of 100 m, 2.5 m apart, posts every 5 m, 6 % uphill along the rows, 8 m headlands"
ground:
  slope_along: 6.0        # %: rise along +x, the rows (issue 23; slopes of 5-10 % are common in hill vineyards)
  slope_across: 0.0       # %: rise along +y, across the rows
  mu: 0.9                 # friction of the ground's MuJoCo geom (the belts' law has its own: config contact.*)
  roughness:              # ISO 8608 2-D isotropic roughness on top (polibot_sim.terrain.iso2d); class: none = off
    class: C              # assumed: a mown grass lane (sigma 1.6 cm over the band)
    seed: 7
    band: [0.1, 4.0]      # cycles/m: 10 m to 0.25 m waves (the live ISO terrain's band)
  # heightmap: {file: field.png, size: [120, 40, 3.0], pos: [50, 0, 0]}   # or a GeoTIFF: {file: dem.tif}
rows:
  count: 10               # issue 23
  spacing: 2.5            # m, row centre to row centre (issue 23; 2-3 m, paper 1)
  length: 100.0           # m (issue 23)
  headland: 8.0           # m of open ground beyond each end of the rows (issue 23)
  side_margin: 2.5        # m of open ground beside the outer rows (one lane)
  at: [0.0, 0.0]          # m: x of the rows' heads, y of the field's centre line
posts:                    # collision geometry: a robot that steers into one stops against it
  spacing: 5.0            # m along a row (assumed: 4-6 m between the posts of a trellised row)
  radius: 0.04            # m (assumed: an 8 cm post)
  height: 1.8             # m above the ground (assumed)
start:                    # or {x: m, y: m, yaw_deg: deg}
  lane: 5                 # between rows 5 and 6 of 10 (1-based), the middle lane
  end: head               # head: before the rows' first posts, facing down the lane (+x); foot: the far end, facing -x
# origin: {latitude: 44.956833, longitude: 7.557210, altitude: 240.0}   # deg, deg, m WGS84; default: the robot
#                                                                      # config's sensors.geodetic_origin
