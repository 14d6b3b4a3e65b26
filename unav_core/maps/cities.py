"""The registry of the six study cities: the only place names, centres and study areas live.

Every table and figure iterates over :data:`CITIES` in this order, so cities without road
data still appear (as "no data" rows) instead of being dropped silently.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class City:
    """One study city.

    Parameters
    ----------
    key
        Lower-case identifier used in file names and on the command line.
    name, name_ar
        English and Arabic names.
    lat, lon
        Centre of the study area (WGS84 degrees).
    radius_m
        Radius of the study area around the centre, in metres: a circle that covers the
        city core (the dense historic and commercial centre and its ring roads).
    shared_file
        File name of the road data in the shared OSM folder, or ``None`` if the machines of
        this project hold no data for the city.
    osm_place
        Place query for ``osmnx`` when the roads must be fetched.
    centre_source
        Where the centre comes from.
    """

    key: str
    name: str
    name_ar: str
    lat: float
    lon: float
    radius_m: float
    shared_file: str | None
    osm_place: str
    centre_source: str


CITIES: tuple[City, ...] = (
    City("baghdad", "Baghdad", "بغداد", 33.3152, 44.3661, 5000.0,
         "baghdad.roads.geojson.gz", "Baghdad, Iraq", "default view of the shared map"),
    City("mosul", "Mosul", "الموصل", 36.3416, 43.1291, 5000.0,
         "mosul.roads.geojson.gz", "Mosul, Iraq", "default view of the shared map"),
    City("basra", "Basra", "البصرة", 30.5085, 47.7804, 5000.0,
         None, "Basra, Iraq", "city centre (OSM place node, approximate)"),
    City("najaf", "Najaf", "النجف", 31.9960, 44.3148, 5000.0,
         None, "Najaf, Iraq", "Imam Ali shrine area (approximate)"),
    City("diyala", "Diyala (Baqubah)", "ديالى (بعقوبة)", 33.7466, 44.6436, 5000.0,
         None, "Baqubah, Diyala, Iraq", "Baqubah city centre (approximate)"),
    City("erbil", "Erbil", "أربيل", 36.1912, 44.0094, 5000.0,
         "erbil.roads.geojson.gz", "Erbil, Iraq", "default view of the shared map"),
)

_BY_KEY = {c.key: c for c in CITIES}


def get_city(key: str) -> City:
    """Return the registered city ``key`` (case-insensitive).

    Raises
    ------
    ValueError
        If the city is not one of the six study cities.
    """
    city = _BY_KEY.get(str(key).strip().lower())
    if city is None:
        known = ", ".join(_BY_KEY)
        raise ValueError(f"unknown city {key!r}: expected one of {known}")
    return city
