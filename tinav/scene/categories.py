"""Object categories, room types and colour names of tinav houses.

The category names are the words people use in instructions ("pass the sofa", "stop by the
bed"). The same list is the label vocabulary of the Environment Representation Graph, so index
``i`` of :data:`CATEGORY_NAMES` is node ``i`` of the ERG and semantic class ``i + 1``.
"""

from __future__ import annotations

from dataclasses import dataclass

# ---------------------------------------------------------------------------------------------
# Colours: a name people say, and an sRGB triple. Objects draw from these so that instructions
# can say "the grey sofa" and mean the colour the renderer shows.
# ---------------------------------------------------------------------------------------------
COLORS: dict[str, tuple[int, int, int]] = {
    "white": (236, 236, 232),
    "grey": (128, 128, 132),
    "black": (38, 38, 42),
    "brown": (120, 78, 44),
    "beige": (214, 196, 160),
    "red": (178, 42, 40),
    "blue": (48, 82, 170),
    "green": (58, 132, 70),
    "yellow": (226, 190, 60),
    "orange": (222, 120, 40),
    "wooden": (156, 108, 64),
    "silver": (186, 190, 196),
    "pink": (222, 140, 160),
    "purple": (110, 70, 140),
}

# Room types, with the name instructions use and the surface palette of each. Floors have two
# tones and a tile size so that every room type has its own look.
ROOM_TYPES: tuple[str, ...] = (
    "bedroom",
    "bathroom",
    "kitchen",
    "living room",
    "dining room",
    "office",
    "hallway",
    "laundry room",
    "closet",
    "family room",
)


@dataclass(frozen=True)
class Material:
    """Surface colours of a room type.

    Attributes:
        floor: the main floor colour (sRGB).
        floor_alt: the second floor tone, used by the tile/plank pattern.
        tile: the pattern period in metres.
        wall: the wall colour.
        ceiling: the ceiling colour.
    """

    floor: tuple[int, int, int]
    floor_alt: tuple[int, int, int]
    tile: float
    wall: tuple[int, int, int]
    ceiling: tuple[int, int, int]


MATERIALS: dict[str, Material] = {
    "bedroom": Material((150, 112, 80), (136, 100, 70), 0.9, (196, 206, 226), (240, 240, 244)),
    "bathroom": Material((220, 224, 228), (150, 170, 186), 0.3, (178, 214, 210), (246, 246, 246)),
    "kitchen": Material((200, 190, 170), (110, 104, 96), 0.45, (236, 226, 190), (244, 242, 236)),
    "living room": Material((170, 128, 86), (150, 110, 72), 1.2, (226, 214, 196), (242, 238, 232)),
    "dining room": Material((126, 86, 58), (112, 74, 50), 1.0, (206, 168, 150), (240, 234, 228)),
    "office": Material((96, 104, 112), (88, 96, 104), 0.6, (200, 210, 190), (236, 236, 236)),
    "hallway": Material((180, 160, 130), (160, 140, 112), 0.5, (230, 230, 224), (248, 248, 248)),
    "laundry room": Material((190, 196, 204), (120, 126, 136), 0.35, (210, 226, 236), (246, 246, 246)),
    "closet": Material((140, 120, 100), (128, 110, 92), 0.7, (220, 210, 230), (238, 238, 238)),
    "family room": Material((112, 132, 110), (100, 120, 98), 1.4, (232, 220, 176), (242, 240, 232)),
}

# How furniture is placed:
#   wall     - stands on the floor with its back to a wall;
#   free     - stands on the floor anywhere in the room, clear of walls;
#   center   - stands near the middle of the room;
#   mounted  - hangs on a wall between the given heights;
#   ceiling  - hangs from the ceiling;
#   flat     - lies flat on the floor (rugs, mats); never an obstacle.
PLACEMENTS = ("wall", "free", "center", "mounted", "ceiling", "flat")

# How an object is built from boxes: one box, or a table (top + four legs), a bed (base +
# headboard), a chair (seat + back), a shelf unit (sides + boards), a sofa (base + back + arms).
SHAPES = ("box", "table", "bed", "chair", "shelf", "sofa")


@dataclass(frozen=True)
class Category:
    """One object category.

    Attributes:
        name: the word used in instructions and as the ERG label.
        placement: one of :data:`PLACEMENTS`.
        size: ((w_min, w_max), (d_min, d_max), (h_min, h_max)) in metres: width along the wall
            it stands against, depth away from it, and height.
        rooms: room type -> expected count per room of that type (fractions are probabilities).
        colors: colour names it may take, from :data:`COLORS`.
        shape: one of :data:`SHAPES`.
        elevation: (min, max) height of the bottom, for mounted and ceiling items; floor items
            stand at 0.
        group: look-alike group; a noisy detector confuses categories of the same group.
    """

    name: str
    placement: str
    size: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
    rooms: dict[str, float]
    colors: tuple[str, ...]
    shape: str = "box"
    elevation: tuple[float, float] = (0.0, 0.0)
    group: str = ""


def _c(name, placement, w, d, h, rooms, colors, shape="box", elevation=(0.0, 0.0), group=""):
    return Category(name, placement, (w, d, h), rooms, tuple(colors.split()), shape, elevation, group)


WOOD = "wooden brown white black"
FABRIC = "grey beige blue green red brown black white"
METAL = "silver white black grey"

CATEGORIES: tuple[Category, ...] = (
    # --- sleeping -----------------------------------------------------------------------------
    _c("bed", "wall", (1.4, 1.9), (1.9, 2.1), (0.5, 0.65), {"bedroom": 1.0}, "white grey blue beige", "bed"),
    _c("bunk bed", "wall", (1.0, 1.1), (1.9, 2.0), (1.6, 1.8), {"bedroom": 0.08}, WOOD, "bed"),
    _c("crib", "wall", (0.7, 0.8), (1.2, 1.3), (0.9, 1.0), {"bedroom": 0.08}, "white wooden", group="bed"),
    _c("nightstand", "wall", (0.4, 0.55), (0.35, 0.45), (0.5, 0.65), {"bedroom": 1.4}, WOOD, group="cabinet"),
    _c("dresser", "wall", (1.0, 1.5), (0.45, 0.55), (0.8, 1.0), {"bedroom": 0.8}, WOOD, group="cabinet"),
    _c("wardrobe", "wall", (1.0, 1.6), (0.55, 0.65), (1.9, 2.2), {"bedroom": 0.6, "closet": 0.4}, WOOD, group="cabinet"),
    _c("chest", "wall", (0.8, 1.0), (0.45, 0.5), (0.45, 0.55), {"bedroom": 0.25}, WOOD, group="cabinet"),
    _c("vanity", "wall", (0.9, 1.2), (0.45, 0.5), (0.75, 0.8), {"bedroom": 0.2}, WOOD, group="desk"),
    # --- seating --------------------------------------------------------------------------------
    _c("sofa", "wall", (1.8, 2.4), (0.85, 0.95), (0.8, 0.9), {"living room": 1.0, "family room": 0.9}, FABRIC, "sofa", group="seat"),
    _c("couch", "free", (1.8, 2.2), (0.85, 0.95), (0.8, 0.9), {"living room": 0.3, "family room": 0.5}, FABRIC, "sofa", group="seat"),
    _c(
        "armchair",
        "free",
        (0.8, 0.95),
        (0.8, 0.9),
        (0.85, 1.0),
        {"living room": 1.0, "family room": 0.7, "bedroom": 0.2, "office": 0.2},
        FABRIC,
        "sofa",
        group="seat",
    ),
    _c(
        "chair",
        "free",
        (0.45, 0.55),
        (0.45, 0.55),
        (0.85, 1.0),
        {"dining room": 1.0, "kitchen": 0.5, "bedroom": 0.3},
        WOOD,
        "chair",
        group="seat",
    ),
    _c("office chair", "free", (0.6, 0.65), (0.6, 0.65), (1.0, 1.15), {"office": 1.0}, "black grey blue", "chair", group="seat"),
    _c(
        "stool",
        "free",
        (0.38, 0.42),
        (0.38, 0.42),
        (0.65, 0.75),
        {"kitchen": 1.2, "laundry room": 0.3},
        "wooden black silver",
        group="seat",
    ),
    _c("bench", "wall", (1.2, 1.6), (0.38, 0.45), (0.45, 0.5), {"hallway": 0.5, "dining room": 0.2, "bedroom": 0.15}, WOOD, group="seat"),
    _c(
        "ottoman",
        "free",
        (0.5, 0.7),
        (0.5, 0.7),
        (0.4, 0.45),
        {"living room": 0.5, "family room": 0.4, "bedroom": 0.15},
        FABRIC,
        group="seat",
    ),
    _c("rocking chair", "free", (0.6, 0.7), (0.8, 0.9), (1.0, 1.1), {"family room": 0.3, "living room": 0.15}, WOOD, "chair", group="seat"),
    _c(
        "bean bag",
        "free",
        (0.8, 0.9),
        (0.8, 0.9),
        (0.55, 0.65),
        {"family room": 0.3, "bedroom": 0.1},
        "red blue green orange purple",
        group="seat",
    ),
    # --- tables -----------------------------------------------------------------------------------
    _c("table", "center", (1.0, 1.4), (0.7, 0.9), (0.72, 0.78), {"kitchen": 0.4, "family room": 0.2}, WOOD, "table", group="table"),
    _c("dining table", "center", (1.6, 2.2), (0.9, 1.1), (0.74, 0.78), {"dining room": 1.0}, WOOD, "table", group="table"),
    _c(
        "coffee table",
        "center",
        (1.0, 1.3),
        (0.55, 0.7),
        (0.4, 0.48),
        {"living room": 1.0, "family room": 0.7},
        WOOD,
        "table",
        group="table",
    ),
    _c(
        "side table",
        "free",
        (0.45, 0.6),
        (0.45, 0.6),
        (0.55, 0.65),
        {"living room": 0.8, "family room": 0.4, "bedroom": 0.2},
        WOOD,
        "table",
        group="table",
    ),
    _c("desk", "wall", (1.2, 1.6), (0.6, 0.75), (0.74, 0.78), {"office": 1.0, "bedroom": 0.35}, WOOD, "table", group="table"),
    _c("kitchen island", "center", (1.6, 2.2), (0.8, 1.0), (0.9, 0.95), {"kitchen": 0.5}, "white grey wooden black"),
    _c("console table", "wall", (1.0, 1.4), (0.3, 0.4), (0.75, 0.85), {"hallway": 0.6, "living room": 0.2}, WOOD, "table", group="table"),
    _c("pool table", "center", (2.2, 2.5), (1.2, 1.4), (0.78, 0.82), {"family room": 0.2}, "green blue red"),
    # --- storage ------------------------------------------------------------------------------------
    _c(
        "bookshelf",
        "wall",
        (0.8, 1.2),
        (0.3, 0.38),
        (1.6, 2.0),
        {"living room": 0.5, "office": 1.0, "family room": 0.4, "bedroom": 0.2},
        WOOD,
        "shelf",
        group="shelf",
    ),
    _c(
        "shelf",
        "mounted",
        (0.8, 1.2),
        (0.22, 0.3),
        (0.04, 0.05),
        {"kitchen": 0.4, "laundry room": 0.8, "closet": 0.8, "office": 0.4},
        WOOD,
        elevation=(1.5, 1.8),
        group="shelf",
    ),
    _c(
        "cabinet",
        "wall",
        (0.8, 1.2),
        (0.45, 0.6),
        (0.8, 1.1),
        {"kitchen": 0.5, "dining room": 0.4, "office": 0.4, "laundry room": 0.5, "bathroom": 0.3},
        WOOD,
        group="cabinet",
    ),
    _c(
        "wall cabinet",
        "mounted",
        (0.8, 1.4),
        (0.32, 0.38),
        (0.6, 0.75),
        {"kitchen": 1.0, "laundry room": 0.5},
        "white wooden grey",
        elevation=(1.5, 1.6),
        group="cabinet",
    ),
    _c("filing cabinet", "wall", (0.45, 0.5), (0.6, 0.65), (1.0, 1.3), {"office": 0.7}, METAL, group="cabinet"),
    _c(
        "tv stand",
        "wall",
        (1.2, 1.8),
        (0.4, 0.5),
        (0.45, 0.6),
        {"living room": 0.8, "family room": 0.8, "bedroom": 0.2},
        WOOD,
        group="cabinet",
    ),
    _c("sideboard", "wall", (1.4, 1.8), (0.45, 0.5), (0.8, 0.9), {"dining room": 0.7}, WOOD, group="cabinet"),
    _c("china cabinet", "wall", (1.0, 1.3), (0.45, 0.5), (1.8, 2.0), {"dining room": 0.4}, WOOD, "shelf", group="shelf"),
    _c("shoe rack", "wall", (0.7, 1.0), (0.3, 0.35), (0.5, 0.9), {"hallway": 0.6, "closet": 0.3}, WOOD, "shelf", group="shelf"),
    _c("coat rack", "free", (0.45, 0.5), (0.45, 0.5), (1.7, 1.85), {"hallway": 0.5}, "black wooden silver"),
    _c(
        "laundry basket",
        "free",
        (0.45, 0.55),
        (0.35, 0.4),
        (0.5, 0.6),
        {"laundry room": 0.9, "bedroom": 0.15, "closet": 0.2, "bathroom": 0.15},
        "white beige blue",
    ),
    _c("storage box", "wall", (0.5, 0.7), (0.4, 0.5), (0.3, 0.45), {"closet": 0.8, "laundry room": 0.3, "office": 0.2}, "brown white blue"),
    _c("toy chest", "wall", (0.8, 0.9), (0.45, 0.5), (0.5, 0.55), {"bedroom": 0.1, "family room": 0.2}, "red blue yellow"),
    # --- kitchen ----------------------------------------------------------------------------------
    _c("refrigerator", "wall", (0.75, 0.9), (0.7, 0.75), (1.75, 1.9), {"kitchen": 1.0}, "white silver black", group="appliance"),
    _c("fridge", "wall", (0.6, 0.7), (0.6, 0.65), (0.85, 1.5), {"kitchen": 0.2, "family room": 0.1}, "white silver", group="appliance"),
    _c("stove", "wall", (0.6, 0.76), (0.6, 0.65), (0.9, 0.92), {"kitchen": 1.0}, "white silver black", group="appliance"),
    _c("oven", "wall", (0.6, 0.7), (0.6, 0.65), (0.9, 1.4), {"kitchen": 0.4}, "silver black", group="appliance"),
    _c("dishwasher", "wall", (0.6, 0.6), (0.6, 0.62), (0.85, 0.88), {"kitchen": 0.7}, "white silver", group="appliance"),
    _c(
        "microwave",
        "mounted",
        (0.5, 0.6),
        (0.35, 0.4),
        (0.3, 0.35),
        {"kitchen": 0.7},
        "white silver black",
        elevation=(1.4, 1.45),
        group="appliance",
    ),
    _c("kitchen counter", "wall", (1.6, 2.6), (0.6, 0.65), (0.9, 0.92), {"kitchen": 1.6}, "white grey wooden black", group="counter"),
    _c(
        "sink",
        "wall",
        (0.6, 0.9),
        (0.5, 0.6),
        (0.85, 0.9),
        {"kitchen": 1.0, "bathroom": 1.0, "laundry room": 0.5},
        "white silver",
        group="sink",
    ),
    _c(
        "trash can",
        "free",
        (0.3, 0.4),
        (0.3, 0.4),
        (0.45, 0.7),
        {"kitchen": 1.0, "office": 0.6, "bathroom": 0.5},
        "silver black white grey",
    ),
    _c("wine rack", "wall", (0.5, 0.8), (0.3, 0.35), (0.9, 1.2), {"dining room": 0.2, "kitchen": 0.15}, WOOD, "shelf", group="shelf"),
    _c("bar", "wall", (1.6, 2.0), (0.55, 0.6), (1.05, 1.1), {"family room": 0.2, "living room": 0.08}, WOOD, group="counter"),
    _c("pantry", "wall", (0.8, 1.0), (0.5, 0.6), (2.0, 2.1), {"kitchen": 0.35}, "white wooden", group="cabinet"),
    # --- bathroom --------------------------------------------------------------------------------
    _c("toilet", "wall", (0.4, 0.45), (0.65, 0.72), (0.75, 0.8), {"bathroom": 1.0}, "white"),
    _c("bathtub", "wall", (1.5, 1.7), (0.7, 0.8), (0.5, 0.6), {"bathroom": 0.6}, "white beige"),
    _c("shower", "wall", (0.85, 1.0), (0.85, 1.0), (2.0, 2.1), {"bathroom": 0.6}, "white silver grey"),
    _c("bathroom cabinet", "wall", (0.6, 0.9), (0.45, 0.5), (0.8, 0.85), {"bathroom": 0.4}, "white wooden", group="cabinet"),
    _c("towel rack", "mounted", (0.5, 0.7), (0.1, 0.12), (0.06, 0.08), {"bathroom": 0.8}, "silver white", elevation=(1.0, 1.3)),
    _c(
        "mirror",
        "mounted",
        (0.5, 1.0),
        (0.04, 0.05),
        (0.7, 1.0),
        {"bathroom": 1.0, "bedroom": 0.4, "hallway": 0.4, "closet": 0.2},
        "silver",
        elevation=(1.1, 1.3),
    ),
    _c("scale", "free", (0.3, 0.32), (0.3, 0.32), (0.04, 0.05), {"bathroom": 0.2}, "white silver black"),
    # --- laundry --------------------------------------------------------------------------------
    _c(
        "washing machine",
        "wall",
        (0.6, 0.62),
        (0.6, 0.65),
        (0.85, 0.88),
        {"laundry room": 1.0, "bathroom": 0.1},
        "white silver",
        group="appliance",
    ),
    _c("dryer", "wall", (0.6, 0.62), (0.6, 0.65), (0.85, 0.88), {"laundry room": 0.9}, "white silver", group="appliance"),
    _c("ironing board", "free", (1.2, 1.3), (0.35, 0.38), (0.85, 0.9), {"laundry room": 0.5}, "white blue grey"),
    _c("water heater", "wall", (0.55, 0.6), (0.55, 0.6), (1.3, 1.5), {"laundry room": 0.4, "closet": 0.1}, "white silver"),
    _c("drying rack", "free", (0.9, 1.1), (0.5, 0.55), (0.9, 1.0), {"laundry room": 0.35}, "white silver"),
    # --- office and media ---------------------------------------------------------------------------
    _c("computer", "free", (0.2, 0.25), (0.45, 0.5), (0.42, 0.48), {"office": 0.6}, "black silver grey", group="electronics"),
    _c("printer", "free", (0.45, 0.5), (0.38, 0.42), (0.3, 0.35), {"office": 0.4}, "white black grey", group="electronics"),
    _c(
        "tv",
        "mounted",
        (1.0, 1.5),
        (0.06, 0.08),
        (0.6, 0.85),
        {"living room": 0.9, "family room": 0.9, "bedroom": 0.4},
        "black",
        elevation=(0.9, 1.1),
        group="electronics",
    ),
    _c(
        "speaker",
        "free",
        (0.25, 0.3),
        (0.25, 0.3),
        (0.9, 1.1),
        {"living room": 0.5, "family room": 0.5},
        "black wooden",
        group="electronics",
    ),
    _c("piano", "wall", (1.4, 1.55), (0.55, 0.65), (1.2, 1.3), {"living room": 0.2, "family room": 0.2}, "black brown white"),
    _c("whiteboard", "mounted", (1.2, 1.8), (0.03, 0.04), (0.8, 1.0), {"office": 0.4}, "white", elevation=(0.9, 1.0), group="picture"),
    _c("exercise bike", "free", (0.55, 0.6), (1.0, 1.1), (1.2, 1.3), {"family room": 0.2, "office": 0.08}, "black grey"),
    _c("treadmill", "free", (0.8, 0.9), (1.7, 1.9), (1.3, 1.4), {"family room": 0.15}, "black grey"),
    _c("fish tank", "wall", (0.9, 1.2), (0.4, 0.45), (1.2, 1.4), {"living room": 0.1, "family room": 0.1, "office": 0.05}, "blue"),
    # --- decoration ------------------------------------------------------------------------------
    _c(
        "painting",
        "mounted",
        (0.6, 1.2),
        (0.03, 0.04),
        (0.5, 0.9),
        {"living room": 1.2, "dining room": 1.0, "bedroom": 0.8, "hallway": 1.0, "office": 0.4, "family room": 0.6},
        "red blue green yellow orange purple",
        elevation=(1.2, 1.4),
        group="picture",
    ),
    _c(
        "picture",
        "mounted",
        (0.3, 0.5),
        (0.03, 0.04),
        (0.3, 0.45),
        {"hallway": 0.8, "bedroom": 0.6, "office": 0.4, "living room": 0.4},
        "black white brown silver",
        elevation=(1.3, 1.5),
        group="picture",
    ),
    _c(
        "poster",
        "mounted",
        (0.5, 0.7),
        (0.01, 0.02),
        (0.7, 1.0),
        {"bedroom": 0.3, "office": 0.3, "family room": 0.3},
        "yellow red blue purple",
        elevation=(1.1, 1.3),
        group="picture",
    ),
    _c(
        "clock",
        "mounted",
        (0.3, 0.4),
        (0.05, 0.06),
        (0.3, 0.4),
        {"kitchen": 0.6, "living room": 0.3, "office": 0.3, "hallway": 0.3},
        "white black wooden",
        elevation=(1.8, 2.0),
    ),
    _c(
        "window",
        "mounted",
        (0.9, 1.5),
        (0.05, 0.06),
        (1.0, 1.3),
        {"bedroom": 1.0, "living room": 1.2, "kitchen": 0.6, "dining room": 0.8, "office": 0.8, "family room": 1.0},
        "white",
        elevation=(0.9, 1.0),
    ),
    _c(
        "curtain",
        "mounted",
        (0.5, 0.7),
        (0.06, 0.1),
        (2.0, 2.2),
        {"bedroom": 0.6, "living room": 0.7, "dining room": 0.4, "family room": 0.4},
        "red blue beige grey white green",
        elevation=(0.3, 0.35),
    ),
    _c(
        "plant",
        "free",
        (0.4, 0.6),
        (0.4, 0.6),
        (0.6, 1.5),
        {"living room": 1.0, "hallway": 0.5, "office": 0.6, "dining room": 0.5, "family room": 0.6, "bedroom": 0.2},
        "green",
    ),
    _c(
        "vase",
        "free",
        (0.25, 0.35),
        (0.25, 0.35),
        (0.5, 0.9),
        {"living room": 0.3, "hallway": 0.3, "dining room": 0.3},
        "white blue red black",
    ),
    _c(
        "lamp",
        "free",
        (0.35, 0.45),
        (0.35, 0.45),
        (1.4, 1.7),
        {"living room": 0.9, "bedroom": 0.5, "office": 0.5, "family room": 0.5},
        "white black beige silver",
        group="light",
    ),
    _c(
        "chandelier",
        "ceiling",
        (0.6, 0.9),
        (0.6, 0.9),
        (0.4, 0.6),
        {"dining room": 1.0, "hallway": 0.15, "living room": 0.25},
        "silver yellow",
        group="light",
    ),
    _c(
        "ceiling fan",
        "ceiling",
        (1.0, 1.2),
        (1.0, 1.2),
        (0.25, 0.3),
        {"bedroom": 0.5, "living room": 0.4, "family room": 0.4, "office": 0.2},
        "white wooden silver",
        group="light",
    ),
    _c(
        "ceiling light",
        "ceiling",
        (0.35, 0.5),
        (0.35, 0.5),
        (0.1, 0.15),
        {"kitchen": 0.8, "bathroom": 0.8, "hallway": 0.8, "laundry room": 0.8, "closet": 0.8, "office": 0.5},
        "white",
        group="light",
    ),
    _c("fireplace", "wall", (1.2, 1.6), (0.4, 0.55), (1.0, 1.2), {"living room": 0.5, "family room": 0.3}, "grey brown white black"),
    _c(
        "radiator",
        "wall",
        (0.6, 1.0),
        (0.1, 0.12),
        (0.5, 0.6),
        {"bedroom": 0.4, "bathroom": 0.3, "hallway": 0.3, "office": 0.3},
        "white grey",
    ),
    _c(
        "rug",
        "flat",
        (1.4, 2.6),
        (1.0, 1.8),
        (0.01, 0.015),
        {"living room": 0.9, "bedroom": 0.6, "dining room": 0.5, "family room": 0.6, "office": 0.3},
        "red blue grey beige green brown",
        group="floor",
    ),
    _c(
        "mat",
        "flat",
        (0.6, 0.9),
        (0.4, 0.6),
        (0.01, 0.015),
        {"bathroom": 0.8, "hallway": 0.5, "kitchen": 0.4, "laundry room": 0.4},
        "blue grey brown green",
        group="floor",
    ),
    _c(
        "sculpture",
        "free",
        (0.35, 0.5),
        (0.35, 0.5),
        (0.9, 1.5),
        {"living room": 0.15, "hallway": 0.15, "dining room": 0.1},
        "white grey black",
    ),
    _c("umbrella stand", "free", (0.25, 0.3), (0.25, 0.3), (0.5, 0.6), {"hallway": 0.3}, "black silver"),
    _c("globe", "free", (0.35, 0.4), (0.35, 0.4), (0.9, 1.0), {"office": 0.2}, "blue"),
    _c("crate", "free", (0.45, 0.6), (0.45, 0.6), (0.35, 0.5), {"closet": 0.3, "laundry room": 0.2}, "wooden brown"),
    _c("suitcase", "free", (0.45, 0.5), (0.25, 0.3), (0.65, 0.75), {"closet": 0.4, "bedroom": 0.1}, "black blue red grey"),
    _c("vacuum cleaner", "free", (0.3, 0.35), (0.3, 0.35), (1.0, 1.1), {"closet": 0.3, "laundry room": 0.2}, "red grey yellow"),
    _c("guitar", "wall", (0.38, 0.42), (0.12, 0.15), (1.0, 1.05), {"bedroom": 0.1, "family room": 0.15}, "brown black red"),
    _c(
        "dog bed",
        "free",
        (0.7, 0.9),
        (0.55, 0.7),
        (0.2, 0.25),
        {"living room": 0.15, "family room": 0.15, "kitchen": 0.1},
        "brown grey red",
    ),
    _c(
        "air conditioner",
        "mounted",
        (0.8, 0.9),
        (0.22, 0.25),
        (0.28, 0.3),
        {"bedroom": 0.3, "living room": 0.3, "office": 0.3},
        "white",
        elevation=(2.1, 2.2),
        group="appliance",
    ),
    _c(
        "heater",
        "free",
        (0.35, 0.45),
        (0.25, 0.3),
        (0.55, 0.65),
        {"bedroom": 0.1, "office": 0.1, "bathroom": 0.1},
        "white black grey",
        group="appliance",
    ),
    _c("bicycle", "wall", (1.6, 1.75), (0.5, 0.6), (0.95, 1.05), {"hallway": 0.1, "family room": 0.05}, "red blue black green"),
    _c("door", "wall", (0.9, 1.1), (0.1, 0.1), (2.0, 2.1), {}, "white wooden brown"),
)

CATEGORY_NAMES: tuple[str, ...] = tuple(c.name for c in CATEGORIES)
CATEGORY_INDEX: dict[str, int] = {name: i for i, name in enumerate(CATEGORY_NAMES)}
NUM_CATEGORIES: int = len(CATEGORIES)
DOOR_CATEGORY: str = "door"


def category(name: str) -> Category:
    """Return the category called ``name``.

    Raises:
        KeyError: if no category has that name.
    """
    return CATEGORIES[CATEGORY_INDEX[name]]


def look_alikes(name: str) -> tuple[str, ...]:
    """Return the other categories of ``name``'s look-alike group (empty if it has none)."""
    group = category(name).group
    if not group:
        return ()
    return tuple(c.name for c in CATEGORIES if c.group == group and c.name != name)
