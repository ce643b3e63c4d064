"""Compiled (numba) graph kernels for the stability certificate: strongly connected
components of a reaction graph.

Imported lazily by executor/control/stability.py (never at ``formca --help`` time); must not
build matrices or decide stability (stability.py does). int64 C-contiguous inputs only.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _visit(w: int, nxt: int, sp: int, csp: int, index: np.ndarray, low: np.ndarray,
           stack: np.ndarray, onstack: np.ndarray, cs_node: np.ndarray, cs_edge: np.ndarray,
           ptr: np.ndarray) -> tuple[int, int, int]:
    """Tarjan's first visit of node w: number it, push it on the component stack and on
    the DFS call stack. Returns the new (nxt, sp, csp)."""
    index[w] = nxt
    low[w] = nxt
    stack[sp] = w
    onstack[w] = True
    cs_node[csp] = w
    cs_edge[csp] = ptr[w]
    return nxt + 1, sp + 1, csp + 1


@njit(cache=True)
def scc_labels(n: int, src: np.ndarray, dst: np.ndarray) -> tuple[int, np.ndarray]:
    """Strongly connected components of the directed graph src[e] -> dst[e] on n nodes
    (Tarjan's algorithm, iterative, O(n + edges)).

    Parameters
    ----------
    n : int, number of nodes.
    src, dst : (E,) int64 C-contiguous arrays, the edges src[e] -> dst[e] (nodes 0..n-1).

    Returns
    -------
    ncomp : int, the number of components.
    label : (n,) int64 array, the component label of each node, in 0..ncomp-1 in the order
        Tarjan completes the components (a component reachable from another has the smaller
        label).
    """
    ne = src.shape[0]
    ptr = np.zeros(n + 1, np.int64)
    for e in range(ne):
        ptr[src[e] + 1] += 1
    for v in range(n):
        ptr[v + 1] += ptr[v]
    adj = np.empty(ne, np.int64)
    fill = ptr[:-1].copy()
    for e in range(ne):
        adj[fill[src[e]]] = dst[e]
        fill[src[e]] += 1
    index = np.full(n, -1, np.int64)
    low = np.zeros(n, np.int64)
    onstack = np.zeros(n, np.bool_)
    stack = np.empty(n, np.int64)
    label = np.full(n, -1, np.int64)
    cs_node = np.empty(n, np.int64)          # explicit DFS call stack: node, next edge
    cs_edge = np.empty(n, np.int64)
    sp = 0
    nxt = 0
    ncomp = 0
    for s in range(n):
        if index[s] != -1:
            continue
        nxt, sp, csp = _visit(s, nxt, sp, 0, index, low, stack, onstack, cs_node, cs_edge,
                              ptr)
        while csp > 0:
            v = cs_node[csp - 1]
            e = cs_edge[csp - 1]
            if e < ptr[v + 1]:
                cs_edge[csp - 1] = e + 1
                w = adj[e]
                if index[w] == -1:
                    nxt, sp, csp = _visit(w, nxt, sp, csp, index, low, stack, onstack,
                                          cs_node, cs_edge, ptr)
                elif onstack[w] and index[w] < low[v]:
                    low[v] = index[w]
            else:
                if low[v] == index[v]:           # v roots a component: pop it
                    while True:
                        sp -= 1
                        w = stack[sp]
                        onstack[w] = False
                        label[w] = ncomp
                        if w == v:
                            break
                    ncomp += 1
                csp -= 1
                if csp > 0:
                    u = cs_node[csp - 1]
                    if low[v] < low[u]:
                        low[u] = low[v]
    return ncomp, label
