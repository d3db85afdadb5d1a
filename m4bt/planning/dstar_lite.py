"""D* Lite (Koenig and Likhachev 2002) on the planner's graph: replanning that reuses the last search.

The graph, the step costs and the passability rules are those of :mod:`m4bt.planning.astar`
(8-connected cells, ``step_base_j + step_terrain_j * (a + b) / 2`` joules per straight step,
sqrt(2) times that diagonally, no corner cutting). The graph is undirected, so the search
runs from the goal towards the robot and keeps, for every cell it reached, g (its cost to the
goal) and rhs (the one-step lookahead ``min over neighbours of step + g``). When cells change
cost, only those cells and their neighbours are updated, and the search repairs the costs
that matter for the robot's cell, in the order of the usual key
``(min(g, rhs) + h(robot, cell) + km, min(g, rhs))``; when the robot moves, ``km`` grows by the
heuristic distance it moved, so that keys in the queue stay lower bounds. The heuristic is
the octile distance times the cheapest step cost of the cost table (constant over changes
of the map, admissible and consistent). The result is exact: after the search, the robot's
g is its cheapest cost to the goal, and moving to the neighbour that minimises
``step + g`` at each cell follows a cheapest path.

The open list is a binary heap with a position index, so a cell can be re-keyed or removed.
Like the A*, the search runs in chunks of ``max_expansions`` so that Python can read the
clock between them.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

SEARCHING, FOUND, EXHAUSTED = 0, 1, 2
"""Status codes of one search chunk (the same meaning as the A*'s)."""


@numba.njit(cache=True, nogil=True, inline="always")
def _less(a1: float, a2: float, b1: float, b2: float) -> bool:
    return a1 < b1 or (a1 == b1 and a2 < b2)


@numba.njit(cache=True, nogil=True)
def _sift_up(
    heap: npt.NDArray[np.int64],
    key1: npt.NDArray[np.float64],
    key2: npt.NDArray[np.float64],
    position: npt.NDArray[np.int64],
    index: int,
) -> None:
    node = heap[index]
    k1, k2 = key1[node], key2[node]
    while index > 0:
        up = (index - 1) >> 1
        other = heap[up]
        if not _less(k1, k2, key1[other], key2[other]):
            break
        heap[index] = other
        position[other] = index
        index = up
    heap[index] = node
    position[node] = index


@numba.njit(cache=True, nogil=True)
def _sift_down(
    heap: npt.NDArray[np.int64],
    key1: npt.NDArray[np.float64],
    key2: npt.NDArray[np.float64],
    position: npt.NDArray[np.int64],
    size: int,
    index: int,
) -> None:
    node = heap[index]
    k1, k2 = key1[node], key2[node]
    while True:
        child = 2 * index + 1
        if child >= size:
            break
        right = child + 1
        if right < size and _less(key1[heap[right]], key2[heap[right]], key1[heap[child]], key2[heap[child]]):
            child = right
        other = heap[child]
        if not _less(key1[other], key2[other], k1, k2):
            break
        heap[index] = other
        position[other] = index
        index = child
    heap[index] = node
    position[node] = index


@numba.njit(cache=True, nogil=True)
def _heap_remove(
    heap: npt.NDArray[np.int64],
    key1: npt.NDArray[np.float64],
    key2: npt.NDArray[np.float64],
    position: npt.NDArray[np.int64],
    size: int,
    node: int,
) -> int:
    """Remove ``node`` (which is in the heap); returns the new size."""
    index = position[node]
    position[node] = -1
    size -= 1
    if index == size:
        return size
    last = heap[size]
    heap[index] = last
    position[last] = index
    _sift_down(heap, key1, key2, position, size, index)
    _sift_up(heap, key1, key2, position, position[last])
    return size


@numba.njit(cache=True, nogil=True, inline="always")
def _octile(a: int, b: int, cols: int) -> float:
    d_row = abs(a // cols - b // cols)
    d_col = abs(a % cols - b % cols)
    return max(d_row, d_col) + (math.sqrt(2.0) - 1.0) * min(d_row, d_col)


@numba.njit(cache=True, nogil=True, inline="always")
def _step(
    codes: npt.NDArray[np.uint8],
    table: npt.NDArray[np.float64],
    cols: int,
    a: int,
    k: int,
    step_base_j: float,
    step_terrain_j: float,
) -> float:
    """Cost of the step from cell ``a`` to its neighbour ``k`` (0..7); inf when not allowed."""
    slot = k if k < 4 else k + 1  # 0..8 without the centre (4)
    row_step = slot // 3 - 1
    col_step = slot - (slot // 3) * 3 - 1
    b = a + row_step * cols + col_step
    cost_a = table[codes[a]]
    cost_b = table[codes[b]]
    if cost_a < 0.0 or cost_b < 0.0:
        return math.inf
    step = step_base_j + step_terrain_j * 0.5 * (cost_a + cost_b)
    if row_step != 0 and col_step != 0:
        if table[codes[a + col_step]] < 0.0 or table[codes[a + row_step * cols]] < 0.0:
            return math.inf
        step *= math.sqrt(2.0)
    return step


@numba.njit(cache=True, nogil=True, inline="always")
def _neighbour(cols: int, a: int, k: int) -> int:
    """Neighbour ``k`` (0..7, row-major around the cell; 7 - k is the opposite one) of cell ``a``."""
    slot = k if k < 4 else k + 1
    return a + (slot // 3 - 1) * cols + slot - (slot // 3) * 3 - 1


@numba.njit(cache=True, nogil=True)
def _update_vertex(
    codes: npt.NDArray[np.uint8],
    table: npt.NDArray[np.float64],
    cols: int,
    node: int,
    goal: int,
    start: int,
    step_base_j: float,
    step_terrain_j: float,
    heuristic_j_per_cell: float,
    g: npt.NDArray[np.float64],
    rhs: npt.NDArray[np.float64],
    heap: npt.NDArray[np.int64],
    key1: npt.NDArray[np.float64],
    key2: npt.NDArray[np.float64],
    position: npt.NDArray[np.int64],
    state: npt.NDArray[np.float64],
) -> None:
    """Recompute rhs(node) from its neighbours and put it in the queue iff it is inconsistent.

    ``state`` holds [heap size, km]. Border cells (impassable) are never updated.
    """
    if table[codes[node]] < 0.0:
        best = math.inf
    elif node == goal:
        best = 0.0
    else:
        best = math.inf
        for k in range(8):
            step = _step(codes, table, cols, node, k, step_base_j, step_terrain_j)
            if step < math.inf:
                candidate = step + g[_neighbour(cols, node, k)]
                if candidate < best:
                    best = candidate
    rhs[node] = best
    size = int(state[0])
    if position[node] >= 0:
        size = _heap_remove(heap, key1, key2, position, size, node)
    if g[node] != rhs[node]:
        lowest = min(g[node], rhs[node])
        key1[node] = lowest + heuristic_j_per_cell * _octile(start, node, cols) + state[1]
        key2[node] = lowest
        heap[size] = node
        position[node] = size
        _sift_up(heap, key1, key2, position, size)
        size += 1
    state[0] = size


@numba.njit(cache=True, nogil=True)
def _changed_cells(old: npt.NDArray[np.uint8], new: npt.NDArray[np.uint8]) -> npt.NDArray[np.int64]:
    """Indices where ``new`` differs from ``old`` (same shape, flat), in ascending order.

    A replan's map differs from the last in a few thousand of a million cells. The maps are read
    once, eight cells (one 64-bit word) at a time; only the words that differ are then compared
    cell by cell. numpy's compare and search read them twice, with a temporary of the map's size.
    """
    count = old.shape[0]
    words = count // 8
    old_words = old[: words * 8].view(np.uint64)
    new_words = new[: words * 8].view(np.uint64)
    differing_words = np.empty(words, dtype=np.int64)  # pages that are never written stay unmapped
    differing = 0
    for w in range(words):
        differing_words[differing] = w
        differing += old_words[w] != new_words[w]
    changed = np.empty(8 * differing + count - 8 * words, dtype=np.int64)
    found = 0
    for d in range(differing):
        start = 8 * differing_words[d]
        for k in range(start, start + 8):
            changed[found] = k
            found += old[k] != new[k]
    for k in range(words * 8, count):
        changed[found] = k
        found += old[k] != new[k]
    return changed[:found].copy()


@numba.njit(cache=True, nogil=True)
def apply_changes(
    codes: npt.NDArray[np.uint8],
    new_codes: npt.NDArray[np.uint8],
    changed: npt.NDArray[np.int64],
    table: npt.NDArray[np.float64],
    cols: int,
    goal: int,
    start: int,
    step_base_j: float,
    step_terrain_j: float,
    heuristic_j_per_cell: float,
    g: npt.NDArray[np.float64],
    rhs: npt.NDArray[np.float64],
    heap: npt.NDArray[np.int64],
    key1: npt.NDArray[np.float64],
    key2: npt.NDArray[np.float64],
    position: npt.NDArray[np.int64],
    state: npt.NDArray[np.float64],
    mark: npt.NDArray[np.int64],
    tag: int,
) -> None:
    """Take the new codes of the ``changed`` cells (padded indices, never the border) and update,
    once each, every cell whose steps they touch: the cells and their eight neighbours.
    ``mark`` holds, per cell, the ``tag`` of the last call that updated it."""
    for j in range(changed.shape[0]):
        codes[changed[j]] = new_codes[changed[j]]
    for j in range(changed.shape[0]):
        cell = changed[j]
        for k in range(9):
            node = cell if k == 8 else _neighbour(cols, cell, k)
            if mark[node] == tag:
                continue
            mark[node] = tag
            _update_vertex(
                codes, table, cols, node, goal, start, step_base_j, step_terrain_j,
                heuristic_j_per_cell, g, rhs, heap, key1, key2, position, state,
            )  # fmt: skip


@numba.njit(cache=True, nogil=True)
def compute_shortest_path(
    codes: npt.NDArray[np.uint8],
    table: npt.NDArray[np.float64],
    cols: int,
    goal: int,
    start: int,
    step_base_j: float,
    step_terrain_j: float,
    heuristic_j_per_cell: float,
    g: npt.NDArray[np.float64],
    rhs: npt.NDArray[np.float64],
    heap: npt.NDArray[np.int64],
    key1: npt.NDArray[np.float64],
    key2: npt.NDArray[np.float64],
    position: npt.NDArray[np.int64],
    state: npt.NDArray[np.float64],
    max_expansions: int,
) -> tuple[int, int]:
    """Repair g until the robot's cell ``start`` is consistent; (status, expansions done)."""
    done = 0
    h_start = 0.0
    while True:
        size = int(state[0])
        start_key1 = min(g[start], rhs[start]) + h_start + state[1]
        start_key2 = min(g[start], rhs[start])
        if size == 0:
            return (FOUND if rhs[start] < math.inf and g[start] == rhs[start] else EXHAUSTED), done
        top = heap[0]
        if not _less(key1[top], key2[top], start_key1, start_key2) and rhs[start] == g[start]:
            return (FOUND if g[start] < math.inf else EXHAUSTED), done
        if done >= max_expansions:
            return SEARCHING, done
        lowest = min(g[top], rhs[top])
        new_key1 = lowest + heuristic_j_per_cell * _octile(start, top, cols) + state[1]
        new_key2 = lowest
        if _less(key1[top], key2[top], new_key1, new_key2):
            key1[top], key2[top] = new_key1, new_key2
            _sift_down(heap, key1, key2, position, size, 0)
            continue
        done += 1
        state[0] = _heap_remove(heap, key1, key2, position, size, top)
        if g[top] > rhs[top]:
            g[top] = rhs[top]
            for k in range(8):
                node = _neighbour(cols, top, k)
                if table[codes[node]] >= 0.0 and node != goal:
                    step = _step(codes, table, cols, node, 7 - k, step_base_j, step_terrain_j)
                    if step + g[top] < rhs[node]:
                        rhs[node] = step + g[top]
                        size = int(state[0])
                        if g[node] == rhs[node]:
                            if position[node] >= 0:
                                state[0] = _heap_remove(heap, key1, key2, position, size, node)
                            continue
                        # rhs fell, so the key can only fall: re-key in place, or queue the cell.
                        low = min(g[node], rhs[node])
                        key1[node] = low + heuristic_j_per_cell * _octile(start, node, cols) + state[1]
                        key2[node] = low
                        if position[node] < 0:
                            heap[size] = node
                            position[node] = size
                            state[0] = size + 1
                        _sift_up(heap, key1, key2, position, position[node])
        else:
            g[top] = math.inf
            _update_vertex(
                codes, table, cols, top, goal, start, step_base_j, step_terrain_j,
                heuristic_j_per_cell, g, rhs, heap, key1, key2, position, state,
            )  # fmt: skip
            for k in range(8):
                node = _neighbour(cols, top, k)
                _update_vertex(
                    codes, table, cols, node, goal, start, step_base_j, step_terrain_j,
                    heuristic_j_per_cell, g, rhs, heap, key1, key2, position, state,
                )  # fmt: skip


@numba.njit(cache=True, nogil=True)
def trace_path(
    codes: npt.NDArray[np.uint8],
    table: npt.NDArray[np.float64],
    cols: int,
    goal: int,
    start: int,
    step_base_j: float,
    step_terrain_j: float,
    g: npt.NDArray[np.float64],
) -> npt.NDArray[np.int64]:
    """(M, 2) cells (row, col) of the unpadded grid from ``start`` to ``goal``, each step to the
    neighbour that minimises step + g; empty when the walk does not reach the goal. Along a path
    of consistent cells g falls at every step (each step costs more than nothing), so a step to a
    cell whose g is no lower ends the walk at once: the walk has met cells the repair left
    inconsistent, and would otherwise circle among them for up to one step per cell of the grid
    (190 ms on the 1000 x 1000 costmap)."""
    limit = codes.shape[0]
    path = np.empty(limit, dtype=np.int64)
    path[0] = start
    count = 1
    node = start
    while node != goal and count < limit:
        best, best_node = math.inf, -1
        for k in range(8):
            step = _step(codes, table, cols, node, k, step_base_j, step_terrain_j)
            if step < math.inf:
                neighbour = _neighbour(cols, node, k)
                candidate = step + g[neighbour]
                if candidate < best:
                    best, best_node = candidate, neighbour
        if best_node < 0 or best == math.inf or not g[best_node] < g[node]:
            return np.zeros((0, 2), dtype=np.int64)
        node = best_node
        path[count] = node
        count += 1
    if node != goal:
        return np.zeros((0, 2), dtype=np.int64)
    cells = np.empty((count, 2), dtype=np.int64)
    for j in range(count):
        cells[j, 0] = path[j] // cols - 1
        cells[j, 1] = path[j] % cols - 1
    return cells


class DStarLiteState:
    """The search state kept between plans to one goal on grids of one shape.

    Cells are indices of the padded grid (a border of impassable cells, ``cols`` columns).
    """

    def __init__(
        self,
        codes: npt.NDArray[np.uint8],
        table: npt.NDArray[np.float64],
        cols: int,
        goal: int,
        start: int,
        step_base_j: float,
        step_terrain_j: float,
    ) -> None:
        n = codes.shape[0]
        self.codes = codes.copy()
        self.table = table
        self.cols = cols
        self.goal = goal
        self.start = start
        self.step_base_j = step_base_j
        self.step_terrain_j = step_terrain_j
        passable = table[table >= 0.0]
        # The cheapest step of the cost table, whatever the map: constant while the map changes.
        self.heuristic_j_per_cell = step_base_j + step_terrain_j * float(
            passable.min() if passable.size else 0.0
        )
        self.g = np.full(n, math.inf)
        self.rhs = np.full(n, math.inf)
        self.heap = np.empty(n, dtype=np.int64)
        self.key1 = np.empty(n, dtype=np.float64)
        self.key2 = np.empty(n, dtype=np.float64)
        self.position = np.full(n, -1, dtype=np.int64)
        self.mark = np.zeros(n, dtype=np.int64)
        self.updates = 0
        """Calls of :meth:`update_codes` that changed a cell (the tag of ``mark``)."""
        self.state = np.zeros(2, dtype=np.float64)
        """[heap size, km]."""
        self.rhs[goal] = 0.0
        self.key1[goal] = self.heuristic_j_per_cell * _octile(start, goal, cols)
        self.key2[goal] = 0.0
        self.heap[0] = goal
        self.position[goal] = 0
        self.state[0] = 1

    def move_start(self, start: int) -> None:
        """The robot is now at ``start``: km grows by the heuristic distance it moved."""
        self.state[1] += self.heuristic_j_per_cell * _octile(self.start, start, self.cols)
        self.start = start

    def update_codes(self, new_codes: npt.NDArray[np.uint8]) -> int:
        """Take the codes of the new grid (same shape); returns how many cells changed."""
        changed = _changed_cells(self.codes, new_codes)
        if changed.shape[0]:
            self.updates += 1
            apply_changes(
                self.codes, new_codes, changed, self.table, self.cols, self.goal, self.start,
                self.step_base_j, self.step_terrain_j, self.heuristic_j_per_cell,
                self.g, self.rhs, self.heap, self.key1, self.key2, self.position, self.state,
                self.mark, self.updates,
            )  # fmt: skip
        return int(changed.shape[0])

    def search(self, max_expansions: int) -> tuple[int, int]:
        """One chunk of the repair: (status, expansions). Between chunks the state is sound, so a
        search cut short may go on later, after more changes and moves."""
        status, done = compute_shortest_path(
            self.codes, self.table, self.cols, self.goal, self.start,
            self.step_base_j, self.step_terrain_j, self.heuristic_j_per_cell,
            self.g, self.rhs, self.heap, self.key1, self.key2, self.position, self.state,
            max_expansions,
        )  # fmt: skip
        return int(status), int(done)

    def cells(self) -> npt.NDArray[np.int64]:
        """The cheapest path's cells (M, 2) of the unpadded grid, start to goal (after a FOUND search)."""
        return trace_path(
            self.codes,
            self.table,
            self.cols,
            self.goal,
            self.start,
            self.step_base_j,
            self.step_terrain_j,
            self.g,
        )

    def cost_j(self) -> float:
        """The robot's cost to the goal (J; inf when unreachable)."""
        return float(self.g[self.start])
