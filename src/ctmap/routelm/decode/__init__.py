"""Decoding routes from a trained route model: free, constrained and waypoint modes.

Three ways to turn the model's token distribution into a route, each reported as its own row:

``free``
    Plain greedy generation (argmax over the whole vocabulary until ``[EOS]``), the analogue of what
    the paper measured. Nothing checks the output; the harness does.

``constrained``
    Generation restricted, token by token, to continuations that keep the route valid, so the
    result is valid by construction. The model writes one move token per waypoint (the step from
    the current waypoint ``p`` to the next ``w``); a move is allowed only when the straight segment
    ``p -> w`` (the dataset's Bresenham rasterisation) stays in bounds, on walkable cells, cuts no
    building corner and touches no cell already on the route, and when the destination is still
    reachable from ``w`` once the segment's cells are used up (4-connected components of the free
    cells: a 4-connected path is always a legal continuation, so the check never lets a route into a
    dead end). ``[EOS]`` follows the move that reaches the destination; the first waypoint is the
    start; the derived ``X Y DX DY`` are written by the decoder and ``R`` tokens are set to the
    twin's RSS at the waypoint (rounded to the token's whole dBm), so the stated signal is the true
    one. Moves are checked in the model's order, so only the few best candidates are ever checked.
    Segments are limited to the longest one in the training answers (``max_segment``, Euclidean
    cells): a learned bound, not a planner's. The choice among valid moves is the model's alone:
    beam search over waypoints scored by the sum of the model's log-probabilities of its moves
    (``beam=1`` is greedy, backing up at proven dead ends). No planner cost, distance or signal
    value enters the score; the reachability check is connectivity only. A valid move always exists
    (the first step of a 4-connected path to the end), and when none of the model's likeliest
    moves passes, every legal one is tried. If the length budget (:func:`_waypoint_budget`, a
    bound from the query's walkable shortest distance, never a move), the caller's time cap or, in
    context ``route``, the model's context runs out before the destination, the route is returned
    unfinished and the harness counts it invalid: those are the ways this mode can fail.

    With ``search="astar"`` (``--search astar``), the choice among valid moves is instead the
    model's *most likely route*, found exactly (:func:`decode_most_likely`). A model trained with
    Markov attention and read in context ``step`` gives each move a probability that depends on
    the current waypoint alone, so a route's log-probability is a sum of edge costs
    ``-log p(move | waypoint)`` over a graph of the map's cells, and the most likely route is a
    shortest path: A* over cells, each read by the model once, a greedy pass and then the exact
    one within the time cap. It cannot wander the way a beam can once all its hypotheses share a
    dead-end prefix (a courtyard filled waypoint by waypoint): a partial route dearer than one
    still open is never extended. Still no planner cost: only the model's probabilities.

    With ``samples`` (``--samples N``), the model also *draws* ``N`` routes under the same rules
    (:func:`sample_constrained`: at each waypoint a move sampled from the model's distribution
    restricted to the valid moves), and the answer is the cheapest of the search's route (beam or A*) and the
    draws under the query's objective (:func:`cheapest_route`: the cost ``J`` the harness scores,
    read off the twin's RSS map along each finished route). The model writes every candidate; the
    objective only chooses among whole routes, as a verifier would, and no planner searches. It
    is reported as its own row.

``waypoints``
    The model proposes waypoints (free generation); the exact planner of :mod:`ctmap.routing`
    joins consecutive proposals under the record's objective, unusable proposals (outside the
    map, in a building, unreachable) are skipped, and loops formed where joins overlap are cut.
    This is where the planner does the work: the LLM-A* idea, reported separately.

What the model reads before each move is the decoding ``context`` (:class:`~.reader._Reader`): ``step``
(the default) asks it afresh at every waypoint, "from here to the destination", with that
waypoint's tokens only, exactly the start of a training answer; ``route`` gives it the query and
the whole route so far, as one growing answer. The model is trained the same way for both. With
the route so far in context, a model imitating optimal routes repeats its last move after a
forced deviation and drifts off (the compounding error of behaviour cloning); asked from where it
stands, it heads for the destination again (numbers in ``docs/RESULTS.md``). A model trained with
Markov attention (preset ``markov``) is read in context ``step`` exactly as it was trained: the
record's query and the route header once (their key/value cache kept), then the current
waypoint's ``X Y DX DY (R)`` alone at the positions after them.

The package, one owner per part: :mod:`.loading` (:class:`RouteModel`, its :class:`TrainingRun`,
:func:`load_model`, :func:`untuned_copy`), :mod:`.reader` (the model read step by step),
:mod:`.constraints` (:class:`RouteConstraints`, :class:`RouteState`, the move tables),
:mod:`.search` (what the constrained searches share), one module per strategy (:mod:`.free`,
:mod:`.beam` with the sampling, :mod:`.astar`, :mod:`.waypoints` with the planner's joins), their
interface :mod:`.options` (:class:`DecodeOptions`, :class:`Query`) and :mod:`.entry` (the entry
points, dispatching on the table :data:`STRATEGIES`). Every name is importable from here.

"""

from ...errors import NoRoute
from .astar import astar_texts, decode_most_likely, read_cells
from .beam import _greedy_backtracking, beam_texts, decode_constrained, draw_texts, draws_only_texts, sample_constrained
from .constraints import RouteConstraints, RouteState, _move_table
from .free import _free_stepwise, _hf_generate, decode_free, free_text, free_texts
from .loading import RouteModel, TrainingRun, load_model, untuned_copy
from .options import (ASTAR_PASSES, CONTEXTS, DECODINGS, SEARCHES, DecodeOptions, Query, _check_temperature,
                      _need_twin)
from .entry import (STRATEGIES, _prompt_from, cheapest_route, decode_record, decode_record_notes, generate_route, predict,
                    predict_record)
from .reader import _logsoftmax, _Reader, _Stepper
from .search import (BUDGET_FACTOR, _answer_budget, _constrained_start, _expand, _grow, _Hyp, _legal_moves, _Search,
                     _search_root, _walk_distance, _waypoint_budget, _waypoint_ids)
from .waypoints import join_waypoints, remove_loops, waypoint_texts

__all__ = ["DECODINGS", "SEARCHES", "CONTEXTS", "ASTAR_PASSES", "BUDGET_FACTOR", "STRATEGIES", "DecodeOptions", "Query",
           "RouteModel", "TrainingRun", "load_model", "untuned_copy", "RouteConstraints", "RouteState",
           "decode_free", "decode_constrained", "sample_constrained", "decode_most_likely", "read_cells",
           "join_waypoints", "remove_loops", "free_text", "free_texts", "beam_texts", "draw_texts", "astar_texts",
           "waypoint_texts", "draws_only_texts", "predict_record", "decode_record", "decode_record_notes", "predict",
           "generate_route", "cheapest_route",
           "NoRoute"]
