"""SemanticKITTI class ids used by the simulator's per-point labels.

A ``labels/NNNNNN.label`` file holds one uint32 per point: ``semantic | instance << 16``.
"""

CAR = 10
BICYCLE = 11
OTHER_VEHICLE = 20  # vans, trucks, trailers
PERSON = 30
BICYCLIST = 31
ROAD = 40
SIDEWALK = 48
OTHER_GROUND = 49
BUILDING = 50
FENCE = 51  # fences and low walls
VEGETATION = 70
TRUNK = 71
TERRAIN = 72
POLE = 80
TRAFFIC_SIGN = 81

#: Ground classes (SemanticKITTI's road, parking, sidewalk, other-ground, terrain).
GROUND_CLASSES = (40, 44, 48, 49, 72)

NAMES = {CAR: "car", BICYCLE: "bicycle", OTHER_VEHICLE: "other-vehicle", PERSON: "person",
         BICYCLIST: "bicyclist", ROAD: "road", SIDEWALK: "sidewalk", OTHER_GROUND: "other-ground",
         BUILDING: "building", FENCE: "fence", VEGETATION: "vegetation", TRUNK: "trunk",
         TERRAIN: "terrain", POLE: "pole", TRAFFIC_SIGN: "traffic-sign"}
