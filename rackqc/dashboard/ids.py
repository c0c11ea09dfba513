"""Component ids, one constant each, so a page and its tests never disagree on a string."""

from dash import MATCH

# --- the shell (rackqc/dashboard/app.py) ---------------------------------------------------------
URL = "url"
SESSION = "session-id"
STORE_STATUS = "store-status"

# --- export of every graph (rackqc/dashboard/components.py, rackqc/dashboard/export.py) ------------------
#: Pattern-matching types: {"type": CSV_BUTTON, "graph": <graph id>}.
CSV_BUTTON = "csv-button"
PNG_BUTTON = "png-button"
CSV_DOWNLOAD = "csv-download"
GRAPH = "graph"


def graph(name: str) -> dict:
    """The id of graph ``name``: a dict, so that one export callback serves every graph (MATCH)."""
    return {"type": GRAPH, "graph": name}

# --- overview -----------------------------------------------------------------------------
OV_DAY = "overview-day"
OV_KPIS = "overview-kpis"
OV_FLAGS = "overview-flags"
OV_WORST = "overview-worst"
OV_NIGHT_STATUS = "overview-night-status"
OV_TREND_BY = "overview-trend-by"
OV_TREND = "overview-trend"
OV_SEARCH = "overview-search"
OV_SEARCH_MESSAGE = "overview-search-message"
OV_GRID = "overview-grid"
OV_DRAWN = "overview-drawn"
OV_EFFECTS = "overview-effects"
#: The table's first block of rows, written into the layout (answered in the browser, no round trip).
OV_FIRST_ROWS = "overview-first-rows"
#: A block of rows the browser could not answer from the layout: the server's request.
OV_ROWS_ASKED = "overview-rows-asked"

# --- gear set -----------------------------------------------------------------------------
GS_SERIAL = "gear-set-serial"
GS_GO = "gear-set-go"
GS_ROLL_NOTE = "gear-set-roll-note"
GS_ROLL_EXPLANATION = "gear-set-roll-explanation"
GS_MESSAGE = "gear-set-message"
GS_HEADER = "gear-set-header"
GS_TEST = "gear-set-test"
GS_TRACES = "gear-set-traces"
GS_MULTIBODY = "gear-set-multibody"
GS_MULTIBODY_STATUS = "gear-set-multibody-status"
GS_FORCES = "gear-set-forces"
GS_CMM = "gear-set-cmm"
GS_FLAGS = "gear-set-flags"
GS_STATE = "gear-set-state"
GS_DRAWN = "gear-set-drawn"
GS_ZOOM = "gear-set-zoom"
GS_MODELS = "gear-set-models"
GS_BADGE = "gear-set-badge"
GS_VERDICT = "gear-set-verdict"
GS_LINKS = "gear-set-links"

# --- diagnose -----------------------------------------------------------------------------
DG_SERIAL = "diagnose-serial"
DG_GO = "diagnose-go"
DG_MESSAGE = "diagnose-message"
DG_CHANNEL = "diagnose-channel"
DG_CANDIDATES = "diagnose-candidates"
DG_SWITCHES = "diagnose-switches"
DG_ERROR_TEXT = "diagnose-error-text"
DG_ANGLE = "diagnose-angle"
DG_SPECTRUM = "diagnose-spectrum"
DG_ERROR = "diagnose-error"
DG_POP_BY = "diagnose-population-by"
DG_POP_DAY = "diagnose-population-day"
DG_POP_RUN = "diagnose-population-run"
DG_POP_STATUS = "diagnose-population-status"
DG_POPULATION = "diagnose-population"
DG_STATE = "diagnose-state"
DG_LINKS = "diagnose-links"
DG_FINDINGS = "diagnose-findings"
DG_POP_WARNINGS = "diagnose-population-warnings"

# --- models -------------------------------------------------------------------------------
MD_VERSIONS = "models-versions"
MD_DAY = "models-day"
MD_RUN = "models-run"
MD_STATUS = "models-status"
MD_LADDER = "models-ladder"
MD_SERIAL = "models-serial"
MD_GEAR_SET = "models-gear-set"
MD_STATE = "models-state"

# --- statistics ---------------------------------------------------------------------------
ST_DAYS = "statistics-days"
ST_BATCH = "statistics-batch"
ST_STATION = "statistics-station"
ST_STATUS = "statistics-status"
ST_YIELD = "statistics-yield"
ST_CHECKS = "statistics-checks"
ST_CAPABILITY = "statistics-capability"
ST_CAPABILITY_TABLE = "statistics-capability-table"


def graph_match() -> dict:
    """Every graph, for the one export callback (pattern-matching)."""
    return {"type": GRAPH, "graph": MATCH}
