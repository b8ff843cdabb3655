"""The planar ray casts and distances on hand-built shapes, and rangefinders turning with the heading.

The same functions against ``mujoco.mj_ray`` on the env's own layouts: tests/mjflock/test_parity.py.
"""

import jax
import jax.numpy as jnp
import numpy as np

from mjflock import sensors
from mjflock.layout import Scene

# The functions under test, each compiled once per shape: much faster here than op-by-op dispatch.
ray_circles, ray_boxes, box_distance, clearance, rangefinders, ray_origins, ray_directions = (
    jax.jit(f) for f in (sensors.ray_circles, sensors.ray_boxes, sensors.box_distance, sensors.clearance,
                         sensors.rangefinders, sensors.ray_origins, sensors.ray_directions))

MISS = sensors._BIG
SQRT2 = np.sqrt(2.0)
EAST, NORTH, WEST = jnp.array([1.0, 0.0]), jnp.array([0.0, 1.0]), jnp.array([-1.0, 0.0])
ORIGIN = jnp.zeros(2)


def test_ray_circles():
    centre = jnp.array([[5.0, 0.0], [5.0, 1.0], [0.5, 0.0], [5.0, 0.0]])
    radius = jnp.array([1.0, 1.0, 1.0, 0.0])
    # Head-on: 5 - 1 = 4. Grazing the top of a circle at (5, 1) radius 1: tangent at x = 5. Origin inside
    # the third circle: 0. The fourth has radius 0 (a parked obstacle): never hit.
    np.testing.assert_allclose(ray_circles(ORIGIN, EAST, centre, radius), [4.0, 5.0, 0.0, MISS], atol=1e-5)
    # Looking north, the first two are missed, the third still contains the origin.
    np.testing.assert_allclose(ray_circles(ORIGIN, NORTH, centre, radius), [MISS, MISS, 0.0, MISS])
    # A circle behind the ray is not hit: from (10, 0) looking east, everything lies behind.
    np.testing.assert_allclose(ray_circles(jnp.array([10.0, 0.0]), EAST, centre, radius), [MISS] * 4)


def test_ray_circles_off_axis():
    # From the origin along 45 degrees to a circle of radius 1 at (3, 3): 3 sqrt 2 - 1.
    d = jnp.array([1.0, 1.0]) / SQRT2
    np.testing.assert_allclose(ray_circles(ORIGIN, d, jnp.array([[3.0, 3.0]]), jnp.array([1.0])),
                               [3 * SQRT2 - 1], rtol=1e-6)


def test_ray_circles_broadcast_over_leading_axes():
    origin = jnp.zeros((2, 3, 2))
    direction = jnp.broadcast_to(EAST, (2, 3, 2))
    centre, radius = jnp.array([[5.0, 0.0], [9.0, 0.0]]), jnp.array([1.0, 2.0])
    t = ray_circles(origin, direction, centre, radius)
    assert t.shape == (2, 3, 2)
    np.testing.assert_allclose(t, np.broadcast_to([4.0, 7.0], (2, 3, 2)))


def test_ray_boxes():
    centre = jnp.array([[5.0, 0.0], [5.0, 0.0], [0.0, 0.0], [5.0, 0.0]])
    half = jnp.array([[1.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 0.0]])
    yaw = jnp.array([0.0, jnp.pi / 4, 0.3, 0.0])
    # Face-on: 5 - 1 = 4. The same box turned 45 degrees shows its corner, sqrt 2 from the centre: 5 - sqrt 2.
    # The origin inside the third box: 0. The fourth has zero size (parked): never hit.
    np.testing.assert_allclose(ray_boxes(ORIGIN, EAST, centre, half, yaw), [4.0, 5 - SQRT2, 0.0, MISS],
                               atol=1e-5)
    # Looking west, only the box around the origin is seen.
    np.testing.assert_allclose(ray_boxes(ORIGIN, WEST, centre, half, yaw), [MISS, MISS, 0.0, MISS])


def test_ray_boxes_parallel_to_a_face():
    centre, half, yaw = jnp.array([[5.0, 0.0]]), jnp.array([[1.0, 1.0]]), jnp.zeros(1)
    # Parallel to the top and bottom faces: inside that slab the ray meets the west face at x = 4,
    # along the face's own line it still touches the corner at 4, outside the slab it misses.
    for y, expected in [(0.5, 4.0), (-0.99, 4.0), (1.0, 4.0), (1.01, MISS), (-3.0, MISS)]:
        t = ray_boxes(jnp.array([0.0, y]), EAST, centre, half, yaw)
        np.testing.assert_allclose(t, [expected], atol=1e-6, err_msg=f"y = {y}")
    # Straight up along x = 5 from below: meets the bottom face at y = -1, 9 from (5, -10).
    np.testing.assert_allclose(ray_boxes(jnp.array([5.0, -10.0]), NORTH, centre, half, yaw), [9.0], atol=1e-6)


def test_ray_boxes_rotated_face():
    # A 2 x 4 box turned 90 degrees is 4 wide along x: from the origin to the box at (5, 0) is 5 - 2 = 3.
    t = ray_boxes(ORIGIN, EAST, jnp.array([[5.0, 0.0]]), jnp.array([[1.0, 2.0]]), jnp.array([jnp.pi / 2]))
    np.testing.assert_allclose(t, [3.0], atol=1e-5)


def test_box_distance():
    centre, half = jnp.array([[5.0, 0.0]]), jnp.array([[1.0, 1.0]])
    points = jnp.array([[8.0, 0.0], [7.0, 2.0], [5.0, 0.5], [5.0, 0.0]])
    # Beside a face: 8 - 6 = 2. Off a corner (6, 1): |(1, 1)| = sqrt 2. Inside: -(1 - 0.5) = -0.5, centre -1.
    np.testing.assert_allclose(box_distance(points, centre, half, jnp.zeros(1))[:, 0],
                               [2.0, SQRT2, -0.5, -1.0], atol=1e-6)
    # Turned 45 degrees, the corner points along +x: from (8, 0) it is 3 - sqrt 2 away.
    np.testing.assert_allclose(box_distance(points[:1], centre, half, jnp.array([jnp.pi / 4])),
                               [[3 - SQRT2]], atol=1e-6)
    # A parked box (zero size) is never near anything.
    np.testing.assert_allclose(box_distance(points[:1], centre, jnp.zeros((1, 2)), jnp.zeros(1)), [[MISS]])


def test_clearance_takes_the_nearest_shape():
    scene = Scene(jnp.array([[0.0, 4.0]]), jnp.array([1.0]), jnp.array([[5.0, 0.0]]), jnp.array([[1.0, 1.0]]),
                  jnp.zeros(1))
    # From the origin: circle 4 - 1 = 3, box 5 - 1 = 4; from (5, 3): circle sqrt(25 + 1) - 1 = 4.099, box 2.
    np.testing.assert_allclose(clearance(jnp.array([[0.0, 0.0], [5.0, 3.0]]), scene), [3.0, 2.0], atol=1e-6)


# Seven rays every 30 degrees over -90 .. +90 around the heading, from the agent's centre (assets/flocking.xml).
RAY_ANGLE = jnp.radians(jnp.arange(-90.0, 91.0, 30.0))
NO_OFFSET = jnp.zeros((7, 2))


def readings(scene, heading, pos=ORIGIN, ray_range=5.0):
    return np.asarray(rangefinders(pos[None], jnp.array([heading]), scene, RAY_ANGLE, NO_OFFSET, ray_range)[0])


def test_rangefinders_turn_with_the_heading():
    # One circle of radius 0.5 on each axis, at different distances: east 1.5, north 2.5, west 3.5, south 1.0.
    scene = Scene(jnp.array([[2.0, 0.0], [0.0, 3.0], [-4.0, 0.0], [0.0, -1.5]]), jnp.full(4, 0.5),
                  jnp.zeros((0, 2)), jnp.zeros((0, 2)), jnp.zeros(0))
    east = readings(scene, 0.0)
    north = readings(scene, jnp.pi / 2)
    # Heading east, rays 0, 3, 6 look south, east, north; heading north, they look east, north, west.
    np.testing.assert_allclose(east[[0, 3, 6]], [1.0, 1.5, 2.5], atol=1e-5)
    np.testing.assert_allclose(north[[0, 3, 6]], [1.5, 2.5, 3.5], atol=1e-5)
    # Turning by 90 degrees moves each world direction three rays along: north[k] looks where east[k + 3] does.
    np.testing.assert_allclose(north[:4], east[3:], atol=1e-5)
    assert not np.allclose(north, east)


def test_rangefinders_in_a_square_symmetric_scene():
    # Four equal boxes around the origin, turned so that the scene looks the same every 90 degrees.
    centres = jnp.array([[3.0, 1.0], [-1.0, 3.0], [-3.0, -1.0], [1.0, -3.0]])
    scene = Scene(jnp.zeros((0, 2)), jnp.zeros(0), centres, jnp.full((4, 2), 0.6),
                  jnp.array([0.2, 0.2 + jnp.pi / 2, 0.2 + jnp.pi, 0.2 + 3 * jnp.pi / 2]))
    heading = 0.4
    base = readings(scene, heading)
    assert np.any(base < 5.0) and np.ptp(base) > 0.1, "the rays must see the boxes for the test to mean much"
    for quarter in (1, 2, 3, -1):
        np.testing.assert_allclose(readings(scene, heading + quarter * jnp.pi / 2), base, atol=1e-5)
    assert not np.allclose(readings(scene, heading + jnp.pi / 4), base, atol=1e-3)


def test_rangefinders_clip_to_the_range_and_read_it_on_a_miss():
    scene = Scene(jnp.array([[7.0, 0.0]]), jnp.array([0.5]), jnp.zeros((0, 2)), jnp.zeros((0, 2)), jnp.zeros(0))
    # The circle is 6.5 away, beyond the 5-unit cutoff; every other ray sees nothing. All read 5.
    np.testing.assert_array_equal(readings(scene, 0.0), np.full(7, 5.0))
    np.testing.assert_allclose(readings(scene, 0.0, ray_range=10.0)[3], 6.5, atol=1e-5)


def test_ray_origins_turn_with_the_heading():
    # A site 0.2 ahead and 0.1 to the left of the centre; heading north, that is (-0.1, 0.2) in the world.
    offset = jnp.array([[0.2, 0.1]])
    pos = jnp.array([[1.0, 1.0], [0.0, 0.0]])
    origin = ray_origins(pos, jnp.array([jnp.pi / 2, 0.0]), offset)
    np.testing.assert_allclose(origin[:, 0], [[0.9, 1.2], [0.2, 0.1]], atol=1e-6)
    np.testing.assert_allclose(ray_directions(jnp.array([jnp.pi / 2]), jnp.array([0.0, -jnp.pi / 2]))[0],
                               [[0.0, 1.0], [1.0, 0.0]], atol=1e-6)


def test_rangefinders_per_agent():
    # Two agents in one call: each sees the circle from where it stands.
    scene = Scene(jnp.array([[0.0, 0.0]]), jnp.array([1.0]), jnp.zeros((0, 2)), jnp.zeros((0, 2)), jnp.zeros(0))
    pos = jnp.array([[-3.0, 0.0], [0.0, 4.0]])
    heading = jnp.array([0.0, -jnp.pi / 2])  # both face the circle
    r = rangefinders(pos, heading, scene, RAY_ANGLE, NO_OFFSET, 5.0)
    assert r.shape == (2, 7)
    np.testing.assert_allclose(r[:, 3], [2.0, 3.0], atol=1e-5)
