"""The response to a point force: its module is granwarp/observables/response.py (kept here by name)."""

from .observables.response import (DEFAULT_RESPONSE_SCENE, ResponseResult, ResponseStats,  # noqa: F401
                                   response_figure, response_plan, simulate_response, write_response)
