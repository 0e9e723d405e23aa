"""Configuration of the maritime search simulator: one dataclass, validated, plus named presets.

Every field has a docstring that says what it means physically and why its default is what it is.
``MaritimeSearchConfig.validate()`` (called by ``__post_init__``) raises ``ValueError`` naming the key, the value
and what is allowed, so a typo in an experiment file fails loudly instead of silently training on nonsense.

Presets (:data:`PRESETS`): ``"paper"`` is the paper's table, reproduced; ``"sar"`` is a physically realistic search
and rescue sortie, the headline task; ``"easy"`` (a tutorial-size task in mild weather) and ``"storm"`` (``"sar"`` in
harsh, changing weather) share its platform, sensor and objects. The source of every ``"sar"`` number:

- team and objects: 5 multirotors (the coverage-factor sizing below assumes them); a vessel in distress with two
  persons overboard (the paper's scene);
- speeds: 10 m/s search speed (20 m per 2 s step), 5 m/s climb and descent (10 m per step). The DJI Matrice 30T
  specification gives 23 m/s top speed, 6 m/s ascent, 5 m/s descent; survey flights run at 5-15 m/s;
- horizon: 300 steps of 2 s, 10 min on station, a quarter of the M30T's 41 min endurance (transit and reserve);
- altitude: 10-120 m, the 120 m ceiling of the EU open category (Regulation (EU) 2019/947) and of FAA Part 107
  (400 ft); launched at 30-60 m;
- camera: the M30T / Zenmuse H20 wide camera, 12 MP, 4000 × 3000 px, 84° diagonal field of view, i.e. 71.5°
  horizontal. The analytic detector's pixels on target use it; frames are rendered at 512 × 384 for display;
- objects: a person in the water shows head and shoulders in a lifejacket, about 0.5 × 0.4 m (the "person in
  water" search object of the IAMSAR Manual, Vol. II); a 12 × 4 m fishing vessel;
- datum and area (IAMSAR Manual, Vol. II, ch. 4): the datum is the vessel's last known position; the persons lie
  within the probable error E = 500 m of it; the search area is the 2E × 2E square around the datum, sized so that
  the team reaches a coverage factor C = W·L/A of about 1 within the horizon. The parallel sweep's sweep width for
  this sensor is W ≈ 33 m at its 25 m altitude (averaged over the weather ranges) and L = 5 × 10 m/s × 600 s =
  30 km, so C = 0.98 (``lawnmower_altitude``; ``benchmarks/sar_references.py`` records it);
- drift: leeway and Stokes drift as in every preset (:mod:`maritime_env.ocean`), eddy diffusivity 0.05 m²/s
  (Okubo 1971, at a 100 m scale);
- weather: the paper's ranges (fog 0-0.3, rain 0-1, wave amplitude 4-80 cm). With this sensor a person is
  confirmable from 120 m in clear, calm air and only below about 20 m in fog, rain and a rough sea: the weather
  decides from which altitudes a person can be confirmed; the vessel is confirmable from anywhere.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["ACTION_TYPES", "ALTITUDE_CONTROLS", "DETECTORS", "HORIZONTAL_CONTROLS", "MAP_OBJECTS", "PRESETS", "REWARDS",
           "V0_OVERRIDES", "WEATHER_SCALES", "MaritimeSearchConfig", "make_config"]

#: Allowed values of the string-valued fields.
ACTION_TYPES = ("continuous", "discrete")
ALTITUDE_CONTROLS = ("target", "rate")
HORIZONTAL_CONTROLS = ("velocity", "waypoint")
#: The built-in detector names; :func:`maritime_env.detectors.register_detector` adds more (the config accepts any
#: name in :func:`maritime_env.detectors.registered_detectors`).
DETECTORS = ("analytic", "image", "onnx")
REWARDS = ("pos", "detections", "information")
#: what the belief map models (``map_objects``)
MAP_OBJECTS = ("all", "persons")

#: The overrides that give a config the v0 interface (``MaritimeSearch-v0``, ``maritime_search_v0``): no belief map in
#: the observation, the paper's detection-count reward.
V0_OVERRIDES: dict[str, Any] = {"belief_map": False, "reward": "detections", "altitude_control": "rate"}

#: The scale of each weather/sea-state quantity (what a value *can* be, not what an episode draws).
#: fog and rain are AirSim's 0-1 sliders; wave length and amplitude are the Unreal ocean's units (cm).
WEATHER_SCALES: dict[str, tuple[float, float]] = {
    "fog": (0.0, 1.0),
    "rain": (0.0, 1.0),
    "wave_length": (100.0, 20000.0),
    "wave_amplitude": (0.0, 300.0),
}

_RANGE_TO_WEATHER = {
    "fog_range": "fog",
    "rain_range": "rain",
    "wave_length_range": "wave_length",
    "wave_amplitude_range": "wave_amplitude",
}


@dataclass(frozen=True)
class MaritimeSearchConfig:
    """All the knobs of :mod:`maritime_env`. Defaults are the paper's table (preset ``"paper"``).

    Units: metres, seconds, one step = ``step_duration_s`` seconds; weather in the paper's simulator units
    (fog/rain sliders 0-1, wave length/amplitude in cm).
    """

    # --- the paper's environment table (supplement, Table "configurations") ---
    n_uavs: int = 5
    """Number of UAVs (agents ``uav_0 … uav_{n-1}``). Paper: 5."""
    n_persons: int = 2
    """Persons in the water to find (class 0). Paper: 2."""
    n_ships: int = 1
    """Ships (class 1). Paper: 1; the first ship's initial position is shared with every UAV in its observation."""
    area_size: float = 500.0
    """Side of the square search area [m]; positions live in [0, area_size]². Paper: 500 m × 500 m."""
    max_altitude: float = 500.0
    """Top of the altitude band [m]. Paper: 500 m."""
    max_steps: int = 200
    """Episode length before truncation. Paper: 200."""
    max_speed: float = 1.0
    """Largest displacement per step along each horizontal axis [m/step] (and vertically, unless
    ``max_climb_speed`` is set). Paper: 1 m/step."""
    fog_range: tuple[float, float] = (0.0, 0.3)
    """Fog slider drawn uniformly per episode. Paper: [0, 0.3] (above 0.3 the detector fails outright)."""
    rain_range: tuple[float, float] = (0.0, 1.0)
    """Rain slider drawn uniformly per episode. Paper: [0, 1]."""
    wave_length_range: tuple[float, float] = (521.0, 6000.0)
    """Wave length [cm] drawn uniformly per episode. Paper: [521, 6000]."""
    wave_amplitude_range: tuple[float, float] = (4.0, 80.0)
    """Wave amplitude [cm] drawn uniformly per episode; significant wave height H = 2·amplitude. Paper: [4, 80]."""

    # --- interface choices ---
    action_type: str = "continuous"
    """``"continuous"``: Box(-1, 1, (3,)): a horizontal velocity × max_speed and the altitude command (see
    ``altitude_control``); ``"discrete"``: Discrete(7) hover/±x/±y (max_speed)/±z (climb_speed)."""
    altitude_control: str = "target"
    """What the third continuous action component commands (discrete actions always climb or descend one
    ``climb_speed`` step). ``"target"`` (v1 default): a target altitude, −1 … 1 ↦ ``min_altitude`` … ``max_altitude``,
    flown to at up to ``climb_speed`` per step (a multirotor autopilot's altitude-hold / position mode).
    ``"rate"`` (v0): a climb rate × ``climb_speed``, so holding an altitude takes an action of exactly 0.
    ``benchmarks/altitude_control.py`` measures why target is the default: a learner's deterministic policy under
    rate control drifts to a wall of the altitude band (the floor or the ceiling), since it must command exactly 0 to
    hold an altitude."""
    horizontal_control: str = "velocity"
    """What the first two continuous action components command (discrete actions always move one ``max_speed`` step).
    ``"velocity"``: a horizontal velocity, (vx, vy) × ``max_speed`` per step. ``"waypoint"``: a waypoint relative to
    the UAV, (vx, vy) × ``waypoint_range``, flown to at up to ``max_speed`` per axis and step (a multirotor
    autopilot's go-to-position mode); re-issued every step, so a policy steers by pointing at a cell of its map crop,
    and a small mean action still flies at full speed."""
    waypoint_range: float | None = None
    """How far [m] a full waypoint action points (``horizontal_control="waypoint"``). None: half the belief map
    crop's width (``map_crop`` / 2 cells), so every waypoint is a place the UAV's ``map`` observation shows."""
    detector: str = "analytic"
    """``"analytic"``: the vectorized physics detector; ``"image"``: render each camera frame and run the OpenCV
    detector on it (slow, for validation and figures); ``"onnx"``: render and run a YOLOv8 / YOLO-World ONNX file
    (``detector_weights``) through OpenCV's DNN module; or a name added by
    :func:`maritime_env.detectors.register_detector`."""
    detector_weights: str | None = None
    """Path of the file-based detector's weights (``detector="onnx"``: the ``.onnx`` file; needed there). Never
    downloaded; a missing file raises ``FileNotFoundError`` when the env is built. None for ``"analytic"``/``"image"``."""
    detector_classes: tuple[tuple[str | int, int], ...] | None = None
    """The model's classes mapped onto the project's, as ``(model class name or index, 0 person | 1 ship)`` pairs
    (a dict is accepted and stored as its pairs, so the config stays hashable and serializable), e.g.
    ``{"a person in water": 0, "ship": 1}``; unmapped model classes are dropped. None: the detector's default
    (:class:`maritime_env.detectors.ONNXDetector`). None for ``"analytic"``/``"image"``."""
    reward: str = "pos"
    """``"pos"`` (default): the search-theory reward, a bonus per newly confirmed object minus a penalty per false
    confirmation, plus the potential-based shaping ``pos_reward_scale · (shaping_gamma · POS' − POS)`` with POS the
    team's probability of success on its belief map (``belief_map`` must be on; module docstring of
    :mod:`maritime_env.parallel_env`). ``"detections"``: the paper's reward, the number of ground-truth objects
    detected (correct class) in the image (the v0 default); ``"information"``: the increase of the team's best
    locational probability per object (paper Eq. (value))."""
    team_reward: bool = True
    """Share one reward among all UAVs. With ``reward="detections"`` the team reward counts *distinct* objects
    detected by any UAV this step, so five UAVs staring at the ship earn no more than one (it rewards spreading
    out), and a centralized critic that sees only the global state can predict it. ``False``: each UAV counts
    the objects in its own image (the paper's literal per-image R_t). The information and POS rewards are always
    team rewards."""
    confirm_bonus: float = 1.0
    """``reward="pos"``: reward per object confirmed for the first time (the task's own objective)."""
    false_confirm_penalty: float = 0.5
    """``reward="pos"``: penalty per false confirmation, a detection reported at or above ``confirm_threshold``
    that is clutter or of the wrong class."""
    pos_reward_scale: float = 1.0
    """``reward="pos"``: weight of the POS shaping term. Its discounted episode sum telescopes to
    γ^T·POS_T − POS_0 (POS_T = 0 after a termination), at most 1 in size; undiscounted, each step also carries
    −(1 − γ)·POS, so monitor returns drift below the confirmations' sum."""
    shaping_gamma: float = 0.99
    """``reward="pos"``: the discount of the potential-based shaping F = γ·Φ(s') − Φ(s), Φ = POS. It leaves the
    optimal policy of the bonus/penalty task unchanged (Ng, Harada and Russell 1999) when it equals the learner's
    discount; the packaged YAMLs use 0.99."""

    observe_weather: bool = False
    """Append the observed weather to each agent's ``"obs"``, before the sensed visibility: fog, rain,
    wave_length/20000, wave_amplitude/300 and the wind direction (cos, sin), the weather block of ``"state"``. Every
    UAV then knows what a planner reading the state knows of the weather (the greedy POS planner plans its altitude
    and its map's drift from it); without it an agent's ``"obs"`` holds the weather only as the sensed visibility
    (the ``"map"`` keys are drifted with the observed weather and scored with its POD, but do not show it).
    ``obs`` grows by 6 elements, so a model trained without it does not load with it."""

    # --- belief map (v1) ---
    belief_map: bool = True
    """Keep the team's belief map (probability of containment over a grid, :mod:`maritime_env.belief`) in every env:
    each agent's observation gains the keys ``"map"`` (an egocentric crop) and ``"map_coarse"`` (the whole map,
    pooled), and ``"state"`` the pooled team map. False: the v0 observation (``"obs"`` and ``"state"`` only)."""
    map_objects: str = "all"
    """Which search objects the belief map models. ``"all"``: the persons and the vessel, each class on a grid of
    its own (its prior, its known drift, its POD): the ``"map"`` keys show each in its own channel, and the ``"pos"``
    reward's POS pools them by count (the expected share of the objects found). ``"persons"``: persons only (the
    vessel's channels read 0, and POS is a person's probability of success)."""
    map_cells: int | None = None
    """Cells per side of the belief map (cell size ``area_size / map_cells``). None: the smallest multiple of
    ``map_coarse`` at least :func:`maritime_env.belief.default_cells` (cells about one camera footprint wide at the
    middle of the start altitudes). It must be a multiple of ``map_coarse``."""
    map_coarse: int = 8
    """Cells per side of the pooled views (``"map_coarse"`` and the state's map): blocks of
    ``map_cells / map_coarse`` cells."""
    map_crop: int | None = None
    """Side of the egocentric crop ``"map"`` in cells, odd (the UAV's cell in the middle). None: 9, or the largest
    odd number not above ``map_cells``."""

    # --- UAVs and camera ---
    min_altitude: float = 10.0
    """Bottom of the altitude band [m]: UAVs are clipped to [min_altitude, max_altitude] (a safety floor above
    the waves; the paper gives only the maximum)."""
    initial_altitude_range: tuple[float, float] = (40.0, 120.0)
    """Start altitude drawn per UAV [m]. Chosen around the altitude where a person stops being resolvable
    (≈ 75 m with the default camera), so climbing/descending is a real decision."""
    camera_fov_deg: float = 80.0
    """Horizontal field of view of the nadir camera [deg] (a typical small-UAV wide camera)."""
    image_size: tuple[int, int] = (256, 144)
    """Camera sensor (width, height) [px]; sets the ground sampling distance of the analytic detector and, unless
    ``render_size`` is set, the rendered frames' size."""
    render_size: tuple[int, int] | None = None
    """Size (width, height) [px] of the rendered camera frames (videos, and the frames a frame-based detector reads);
    None: ``image_size``. The footprint is the camera's, only the pixel grid differs, so its aspect ratio must be
    ``image_size``'s (within 1 %). A real sensor's 12 MP frame is too large to render every step."""
    max_climb_speed: float | None = None
    """Largest vertical displacement per step [m/step]; None: ``max_speed`` (the paper's table gives one speed).
    Multirotors climb and descend slower than they fly."""
    max_detections: int = 8
    """Detection slots k per UAV and step (top-k by confidence); unused slots have confidence 0, object_id -1."""
    step_duration_s: float = 1.0
    """Seconds per step (drift, wave phase). With max_speed 1 m/step this is a slow, careful search."""

    # --- objects ---
    person_size: tuple[float, float] = (1.7, 0.6)
    """Person in water, seen from above (length, width) [m]: floating with a life jacket, arms spread."""
    ship_size: tuple[float, float] = (40.0, 10.0)
    """Ship (length, width) [m]: a small coastal vessel."""
    person_spread: float = 120.0
    """Persons start uniformly within this radius [m] of the ship (people overboard near their vessel), which is
    what makes the shared initial ship position informative."""

    # --- detector (analytic) ---
    detection_n50: float = 2.0
    """Johnson criterion: pixels across the critical dimension for 50 % detection probability."""
    recognition_n50: float = 8.0
    """Johnson criterion for recognition: below it ships and persons get confused."""
    confidence_n50: float = 3.5
    """Effective pixels on target at which the reported confidence is half its maximum."""
    confidence_slope: float = 2.0
    """Slope of confidence vs log effective pixels (log-odds per e-fold of pixels)."""
    confidence_noise: float = 0.25
    """Std of the per-detection noise on the confidence log-odds (modest: ambiguity comes from physics)."""
    max_confidence: tuple[float, float] = (0.92, 0.96)
    """Saturation of the confidence (person, ship): detectors rarely report 1.0."""
    confusion_scale: float = 0.3
    """Probability of a ship/person confusion for an unrecognizable (pixels ≪ recognition_n50) detection."""
    contrast_threshold: float = 0.1
    """Apparent contrast at which a target keeps half its effective pixels. A CNN detector on a small image needs
    more contrast than the human eye's 2 % (Koschmieder's threshold); 10 % makes fog matter for persons too."""
    false_positive_rate: float = 0.6
    """Mean clutter false positives per frame at 1 % whitecap cover (≈ 9 m/s wind) in clear air."""
    clutter_patchiness: float = 1.0
    """Log-amplitude κ of the per-episode spatial clutter field (whitecaps in wind rows and patches): the clutter
    rate is multiplied by exp(κ·c)/E[·], c a sum of three 60-200 m plane waves; 1.0 ≈ ×0.3 … ×3, 0 = uniform."""
    max_false_positives: int = 3
    """Cap on clutter detections per frame (Poisson count, truncated)."""
    false_positive_beta: tuple[float, float] = (2.0, 6.0)
    """Beta(a, b) law of clutter confidences (mean a/(a+b) = 0.25, like a YOLO low-score tail)."""
    confirm_threshold: float = 0.7
    """An object is confirmed once some UAV's locational probability for it reaches this value; the episode
    terminates when every object is confirmed."""

    # --- weather and ocean ---
    weather_change_std: float = 0.0
    """Std per step of a reflected random walk of each weather/sea quantity, as a fraction of its range width
    (0: weather fixed per episode, as in the paper's AirSim runs)."""
    drift_diffusivity: float = 0.01
    """Horizontal eddy diffusivity K [m²/s] of the objects' random walk (step std √(2KΔt))."""
    sun_elevation_range: tuple[float, float] = (20.0, 80.0)
    """Sun elevation drawn per episode [deg]; high sun puts glint into a nadir camera."""

    def __post_init__(self) -> None:
        # tuples from YAML/JSON arrive as lists: normalize so the frozen dataclass is hashable and comparable
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, list):
                object.__setattr__(self, f.name, tuple(value))
        if self.detector_weights is not None and isinstance(self.detector_weights, os.PathLike):
            object.__setattr__(self, "detector_weights", os.fspath(self.detector_weights))
        classes = self.detector_classes
        if isinstance(classes, Mapping):
            object.__setattr__(self, "detector_classes", tuple(classes.items()))
        elif isinstance(classes, tuple) and all(isinstance(p, (list, tuple)) for p in classes):
            object.__setattr__(self, "detector_classes", tuple(tuple(p) for p in classes))
        self.validate()

    # ------------------------------------------------------------------ validation
    def validate(self) -> None:
        """Raise ``ValueError`` naming the key, the value and what is allowed, for any invalid field."""
        _check_int(self, "n_uavs", 1)
        _check_int(self, "n_persons", 0)
        _check_int(self, "n_ships", 1)
        _check_int(self, "max_steps", 1)
        _check_int(self, "max_detections", 1)
        _check_int(self, "max_false_positives", 0)
        if self.max_false_positives > 32:
            raise ValueError(f"max_false_positives={self.max_false_positives!r}: allowed an integer in [0, 32]")
        for name in ("area_size", "max_altitude", "min_altitude", "max_speed", "step_duration_s", "detection_n50",
                     "recognition_n50", "confidence_n50", "confidence_slope", "contrast_threshold"):
            _check_positive(self, name)
        for name in ("confidence_noise", "false_positive_rate", "weather_change_std", "drift_diffusivity",
                     "person_spread", "confusion_scale", "clutter_patchiness"):
            _check_nonnegative(self, name)
        if self.confusion_scale > 1.0:
            raise ValueError(f"confusion_scale={self.confusion_scale!r} is a probability: allowed [0, 1]")
        if not 0.0 < self.confirm_threshold <= 1.0:
            raise ValueError(f"confirm_threshold={self.confirm_threshold!r}: allowed (0, 1]")
        if not 0.0 < self.camera_fov_deg < 180.0:
            raise ValueError(f"camera_fov_deg={self.camera_fov_deg!r}: allowed (0, 180) degrees")
        if self.min_altitude >= self.max_altitude:
            raise ValueError(
                f"min_altitude={self.min_altitude!r} must be below max_altitude={self.max_altitude!r}"
            )
        _check_detector(self)
        for name, allowed in (("action_type", ACTION_TYPES), ("altitude_control", ALTITUDE_CONTROLS),
                              ("horizontal_control", HORIZONTAL_CONTROLS), ("reward", REWARDS)):
            value = getattr(self, name)
            if value not in allowed:
                raise ValueError(f"{name}={value!r} is unknown: allowed {', '.join(map(repr, allowed))}")
        if not isinstance(self.team_reward, bool):
            raise ValueError(f"team_reward={self.team_reward!r}: allowed True or False")
        # ranges
        for name, weather in _RANGE_TO_WEATHER.items():
            low, high = _check_pair(self, name)
            scale_low, scale_high = WEATHER_SCALES[weather]
            if not scale_low <= low <= high <= scale_high:
                raise ValueError(
                    f"{name}={getattr(self, name)!r}: need {scale_low} <= low <= high <= {scale_high} "
                    f"(the {weather} scale)"
                )
        low, high = _check_pair(self, "initial_altitude_range")
        if not self.min_altitude <= low <= high <= self.max_altitude:
            raise ValueError(
                f"initial_altitude_range={self.initial_altitude_range!r}: need min_altitude ({self.min_altitude}) "
                f"<= low <= high <= max_altitude ({self.max_altitude})"
            )
        low, high = _check_pair(self, "sun_elevation_range")
        if not 0.0 <= low <= high <= 90.0:
            raise ValueError(f"sun_elevation_range={self.sun_elevation_range!r}: need 0 <= low <= high <= 90 degrees")
        for name in ("person_size", "ship_size"):
            length, width = _check_pair(self, name)
            if not (length > 0 and width > 0):
                raise ValueError(f"{name}={getattr(self, name)!r}: length and width must be > 0 metres")
        a, b = _check_pair(self, "false_positive_beta")
        if not (a > 0 and b > 0):
            raise ValueError(f"false_positive_beta={self.false_positive_beta!r}: both Beta parameters must be > 0")
        c_person, c_ship = _check_pair(self, "max_confidence")
        if not (0 < c_person <= 1 and 0 < c_ship <= 1):
            raise ValueError(f"max_confidence={self.max_confidence!r}: both must be in (0, 1]")
        if (not isinstance(self.image_size, tuple) or len(self.image_size) != 2
                or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 8 for s in self.image_size)):
            raise ValueError(f"image_size={self.image_size!r}: need (width, height), integers >= 8 pixels")
        if self.render_size is None and max(self.image_size) > 4096:
            raise ValueError(f"image_size={self.image_size!r} is larger than the 4096 px a rendered frame may have: set "
                             "render_size (the rendered frames' size, same aspect ratio)")
        if self.render_size is not None:
            size = self.render_size
            if (not isinstance(size, tuple) or len(size) != 2
                    or not all(isinstance(s, int) and not isinstance(s, bool) and 8 <= s <= 4096 for s in size)):
                raise ValueError(f"render_size={size!r}: allowed None or (width, height), integers in [8, 4096] pixels")
            aspect, sensor = size[0] / size[1], self.image_size[0] / self.image_size[1]
            if abs(aspect / sensor - 1.0) > 0.01:
                raise ValueError(f"render_size={size!r} has aspect ratio {aspect:.3f}, image_size={self.image_size!r} "
                                 f"{sensor:.3f}: allowed the same aspect ratio (within 1 %)")
        _check_optional_positive(self, ("max_climb_speed", "waypoint_range"))
        _check_map(self)

    # ------------------------------------------------------------------ derived sizes
    @property
    def map_shape(self) -> tuple[int, int, int]:
        """(cells, coarse cells, crop cells) per side of the belief map in force (``map_cells``, ``map_coarse``,
        ``map_crop`` with their defaults resolved)."""
        coarse = self.map_coarse
        cells = self.map_cells
        if cells is None:
            cells = coarse * math.ceil(default_map_cells(self) / coarse)
        crop = self.map_crop
        if crop is None:
            crop = min(9, cells if cells % 2 else cells - 1)
        return int(cells), int(coarse), int(crop)

    @property
    def climb_speed(self) -> float:
        """The vertical speed limit in force [m/step]: ``max_climb_speed``, else ``max_speed``."""
        return float(self.max_speed if self.max_climb_speed is None else self.max_climb_speed)

    @property
    def waypoint_reach(self) -> float:
        """The offset [m] of a full waypoint action in force: ``waypoint_range``, else half the map crop's width."""
        if self.waypoint_range is not None:
            return float(self.waypoint_range)
        cells, _, crop = self.map_shape
        return 0.5 * crop * self.area_size / cells

    @property
    def speed_limits(self) -> tuple[float, float, float]:
        """(x, y, z) displacement per step at full action [m/step]."""
        return (self.max_speed, self.max_speed, self.climb_speed)

    @property
    def frame_size(self) -> tuple[int, int]:
        """The rendered camera frames' (width, height): ``render_size``, else ``image_size``."""
        return tuple(self.image_size if self.render_size is None else self.render_size)  # type: ignore[return-value]

    @property
    def detection_image_size(self) -> tuple[int, int]:
        """The pixel grid of the detection rows (u, v, w, h): the sensor's for the analytic detector, the rendered
        frames' for a frame-based detector."""
        return tuple(self.image_size) if self.detector == "analytic" else self.frame_size  # type: ignore[return-value]

    @property
    def n_objects(self) -> int:
        """Persons first (rows 0 … n_persons-1, class 0), then ships (class 1)."""
        return self.n_persons + self.n_ships

    def replace(self, **overrides: Any) -> MaritimeSearchConfig:
        """A copy with some fields changed (validated); unknown keys raise ``ValueError``."""
        _check_keys(overrides)
        return dataclasses.replace(self, **overrides)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _check_keys(overrides: dict[str, Any]) -> None:
    known = {f.name for f in dataclasses.fields(MaritimeSearchConfig)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown config key(s) {unknown}: allowed {sorted(known)}")


def _check_detector(cfg: MaritimeSearchConfig) -> None:
    from maritime_env.detectors import registered_detectors

    registered = registered_detectors()
    if not isinstance(cfg.detector, str) or cfg.detector not in registered:
        raise ValueError(f"detector={cfg.detector!r} is not registered: registered {', '.join(map(repr, registered))} "
                         "(maritime_env.detectors.register_detector adds one)")
    weights, classes = cfg.detector_weights, cfg.detector_classes
    if weights is not None and (not isinstance(weights, str) or not weights):
        raise ValueError(f"detector_weights={weights!r}: allowed None or a non-empty path string")
    if classes is not None:
        if not isinstance(classes, tuple) or not classes:
            raise ValueError(f"detector_classes={classes!r}: allowed None or a non-empty mapping "
                             "{model class name or index: 0 (person) | 1 (ship)}")
        for pair in classes:
            ok = isinstance(pair, tuple) and len(pair) == 2
            key, value = pair if ok else (None, None)
            if not ok or isinstance(key, bool) or not isinstance(key, (str, int)) or isinstance(value, bool) \
                    or value not in (0, 1):
                raise ValueError(f"detector_classes={classes!r}: entry {pair!r} must map a model class name (str) or "
                                 "index (int) to 0 (person) or 1 (ship)")
    if cfg.detector in ("analytic", "image") and (weights is not None or classes is not None):
        raise ValueError(f"detector_weights={weights!r} / detector_classes={classes!r} are for file-based detectors "
                         f"(e.g. 'onnx'); detector={cfg.detector!r} takes neither: leave them None")
    if cfg.detector == "onnx" and weights is None:
        raise ValueError("detector_weights=None: detector='onnx' needs the path of a YOLOv8 / YOLO-World ONNX file")


def _check_optional_positive(cfg: MaritimeSearchConfig, names: tuple[str, ...]) -> None:
    """Fields that are None (derived: ``climb_speed``, ``waypoint_reach``) or a positive number."""
    for name in names:
        if getattr(cfg, name) is not None:
            _check_positive(cfg, name)


def default_map_cells(config: MaritimeSearchConfig) -> int:
    """Cells per side of a belief map whose cells are no wider than the camera footprint (2 z tan(fov / 2)) at the
    middle of the start altitudes, the altitudes a search flies at: one look covers about one cell."""
    z = 0.5 * (config.initial_altitude_range[0] + config.initial_altitude_range[1])
    width = 2.0 * z * math.tan(math.radians(config.camera_fov_deg) / 2.0)
    return max(1, math.ceil(config.area_size / width))


def _check_map(cfg: MaritimeSearchConfig) -> None:
    for name in ("belief_map", "observe_weather"):
        if not isinstance(getattr(cfg, name), bool):
            raise ValueError(f"{name}={getattr(cfg, name)!r}: allowed True or False")
    if cfg.map_objects not in MAP_OBJECTS:
        raise ValueError(f"map_objects={cfg.map_objects!r}: allowed {list(MAP_OBJECTS)}")
    for name in ("confirm_bonus", "false_confirm_penalty", "pos_reward_scale"):
        _check_nonnegative(cfg, name)
    if not _is_number(cfg.shaping_gamma) or not 0.0 < cfg.shaping_gamma <= 1.0:
        raise ValueError(f"shaping_gamma={cfg.shaping_gamma!r}: allowed (0, 1] (the learner's discount)")
    _check_int(cfg, "map_coarse", 1)
    if cfg.map_coarse > 64:
        raise ValueError(f"map_coarse={cfg.map_coarse!r}: allowed an integer in [1, 64]")
    if cfg.map_cells is not None:
        _check_int(cfg, "map_cells", 1)
        if cfg.map_cells > 1024:
            raise ValueError(f"map_cells={cfg.map_cells!r}: allowed None or an integer in [1, 1024]")
        if cfg.map_cells % cfg.map_coarse:
            raise ValueError(f"map_cells={cfg.map_cells!r} is not a multiple of map_coarse={cfg.map_coarse!r}: the "
                             f"pooled views need whole blocks (allowed multiples of {cfg.map_coarse}, or None)")
    if cfg.map_crop is not None:
        _check_int(cfg, "map_crop", 1)
        if cfg.map_crop % 2 == 0:
            raise ValueError(f"map_crop={cfg.map_crop!r}: allowed an odd number of cells (the UAV's cell in the middle)")
        cells = cfg.map_shape[0]
        if cfg.map_crop > cells:
            largest = cells if cells % 2 else cells - 1
            raise ValueError(f"map_crop={cfg.map_crop!r} is larger than the map ({cells} cells per side, map_cells="
                             f"{cfg.map_cells!r}): allowed an odd number <= {largest}")
    if cfg.belief_map and cfg.map_cells is None and cfg.map_shape[0] > 1024:
        raise ValueError(f"map_cells=None gives {cfg.map_shape[0]} cells per side for area_size={cfg.area_size!r} (cells "
                         "about one camera footprint wide): allowed at most 1024; set map_cells (a multiple of "
                         f"map_coarse={cfg.map_coarse!r}) or belief_map=False")
    if cfg.reward == "pos" and not cfg.belief_map:
        raise ValueError("reward='pos' needs the belief map (belief_map=True): POS is the map's probability of "
                         "success; with belief_map=False use reward='detections' or 'information'")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_int(cfg: MaritimeSearchConfig, name: str, minimum: int) -> None:
    value = getattr(cfg, name)
    if not (isinstance(value, int) and not isinstance(value, bool)) or value < minimum:
        raise ValueError(f"{name}={value!r}: allowed an integer >= {minimum}")


def _check_positive(cfg: MaritimeSearchConfig, name: str) -> None:
    value = getattr(cfg, name)
    if not _is_number(value) or value <= 0:
        raise ValueError(f"{name}={value!r}: allowed a finite number > 0")


def _check_nonnegative(cfg: MaritimeSearchConfig, name: str) -> None:
    value = getattr(cfg, name)
    if not _is_number(value) or value < 0:
        raise ValueError(f"{name}={value!r}: allowed a finite number >= 0")


def _check_pair(cfg: MaritimeSearchConfig, name: str) -> tuple[float, float]:
    value = getattr(cfg, name)
    if not isinstance(value, tuple) or len(value) != 2 or not all(_is_number(v) for v in value):
        raise ValueError(f"{name}={value!r}: allowed a pair of finite numbers (low, high)")
    low, high = value
    if name.endswith("_range") and low > high:
        raise ValueError(f"{name}={value!r}: low must be <= high")
    return float(low), float(high)


#: What ``"sar"``, ``"easy"`` and ``"storm"`` share: a real multirotor and its camera, a person in the water and a
#: fishing vessel, a realistic eddy diffusivity (the module docstring gives the sources).
_REALISTIC_PLATFORM: dict[str, Any] = {
    "max_altitude": 120.0, "min_altitude": 10.0, "max_speed": 20.0, "max_climb_speed": 10.0, "step_duration_s": 2.0,
    "camera_fov_deg": 71.5, "image_size": (4000, 3000), "render_size": (512, 384), "initial_altitude_range": (30.0, 60.0),
    "person_size": (0.5, 0.4), "ship_size": (12.0, 4.0), "drift_diffusivity": 0.05,
}
_SAR = MaritimeSearchConfig(n_uavs=5, n_persons=2, n_ships=1, area_size=2000.0, person_spread=500.0, max_steps=300,
                            **_REALISTIC_PLATFORM)

#: Named configurations. ``"paper"`` is the paper's table; the others say in their docstring why they exist.
PRESETS: dict[str, MaritimeSearchConfig] = {
    # The paper's configuration table, verbatim.
    "paper": MaritimeSearchConfig(),
    # "sar": a physically realistic maritime search and rescue sortie, the headline task of the docs and benchmarks;
    # the module docstring gives the source of every number.
    "sar": _SAR,
    # "easy": a task that learns in minutes on a laptop, for smoke tests, tutorials and hyperparameter sweeps: the
    # sar platform and sensor, 3 UAVs, one person and the vessel, 100 steps (3 min 20 s), mild weather, and a search
    # area sized by the sar rule (the persons within 200 m of the datum, an 800 m area: the 3-UAV team's coverage
    # factor is about 1.2 at the parallel sweep's altitude).
    "easy": MaritimeSearchConfig(
        n_uavs=3, n_persons=1, n_ships=1, area_size=800.0, person_spread=200.0, max_steps=100,
        fog_range=(0.0, 0.1), rain_range=(0.0, 0.3), wave_amplitude_range=(4.0, 30.0), **_REALISTIC_PLATFORM,
    ),
    # "storm": sar in harder, non-stationary weather, to stress ambiguity handling: heavier seas (whitecaps, trough
    # hiding, false positives), denser fog allowed, and weather that changes within the episode so the ambiguity
    # map has a real time dimension.
    "storm": _SAR.replace(fog_range=(0.1, 0.4), rain_range=(0.3, 1.0), wave_amplitude_range=(40.0, 150.0),
                          weather_change_std=0.01),
}


def make_config(preset: str | MaritimeSearchConfig = "paper", **overrides: Any) -> MaritimeSearchConfig:
    """The preset (a name in :data:`PRESETS`, or a config) with ``overrides`` applied and validated."""
    if isinstance(preset, MaritimeSearchConfig):
        base = preset
    elif isinstance(preset, str) and preset in PRESETS:
        base = PRESETS[preset]
    else:
        raise ValueError(f"preset={preset!r} is unknown: allowed {sorted(PRESETS)} or a MaritimeSearchConfig")
    return base.replace(**overrides) if overrides else base

