#!/usr/bin/env python3
"""The house rules the test command keeps (tests/run.sh runs this):

1. No import cycle between files of src/, at any depth. An edge a -> b is
   a file naming module b in a `use` (or `pub use`) or in a path in code
   (`crate::x::y`, `super::x`, `self::x`, or a child module's name);
   `mod x;` declarations are ownership, not imports. A folder's `mod.rs`
   that re-exports its children is an edge to each child, so a child that
   imported through the `mod.rs` would close a cycle.
2. No function in src/ longer than 120 lines (its `fn` line to its closing
   brace) and no file longer than 500 lines.
3. No ISO date (YYYY-MM-DD) in a comment under src/: comments state facts
   about the code; measurements, with their dates, live in results/.

Prints what it found and exits 1 when a rule is broken."""
import os, re, sys

MAX_FN, MAX_FILE = 120, 500


def modules(root):
    files = {}
    for d, _, fs in os.walk(root):
        for f in fs:
            if f.endswith('.rs'):
                p = os.path.join(d, f)
                parts = os.path.relpath(p, root)[:-3].split(os.sep)
                if parts[-1] == 'mod':
                    parts = parts[:-1]
                if parts in (['lib'], ['main']):
                    parts = []
                files[tuple(parts)] = p
    return files


def resolve(files, path):
    for k in range(len(path), -1, -1):
        if tuple(path[:k]) in files:
            return tuple(path[:k])
    return None


def base_of(segs, selfmod):
    if segs[0] == 'crate':
        return [], segs
    if segs[0] == 'self':
        return selfmod, segs
    base = selfmod[:-1]
    while len(segs) > 1 and segs[1] == 'super':
        base = base[:-1]
        segs = segs[1:]
    return base, segs


def import_graph(root):
    files = modules(root)
    edges = {m: set() for m in files}
    for m, p in files.items():
        src = re.sub(r'//[^\n]*', '', open(p).read())
        selfmod = list(m)

        def add(path):
            t = resolve(files, path)
            if t is not None and t != m:
                edges[m].add(t)

        for child in re.findall(r'\bmod\s+([a-z_0-9]+)\s*;', src):
            uses = re.findall(r'\buse\s+(?:\{[^}]*\b)?' + child + r'::', src)
            code = re.findall(r'(?<![:\w])' + child + r'::[A-Za-z_]', re.sub(r'\buse\s[^;]*;', '', src))
            if uses or code:
                add(selfmod + [child])
        for path in re.findall(r'\b((?:crate|super|self)(?:::[A-Za-z_0-9]+)+)', src):
            base, segs = base_of(path.split('::'), selfmod)
            add(base + segs[1:])
        for pre, body in re.findall(r'\b((?:crate|super|self)(?:::[A-Za-z_0-9]+)*)::\{([^;]*?)\}\s*;', src, flags=re.S):
            base, segs = base_of(pre.split('::'), selfmod)
            for item in re.sub(r'\{[^}]*\}', '', body).split(','):
                item = item.strip().split(' as ')[0]
                if item and item != 'self':
                    add(base + segs[1:] + item.split('::'))
    return files, edges


def cycles(edges):
    sys.setrecursionlimit(10000)
    idx, low, stack, on, out, c = {}, {}, [], set(), [], [0]

    def strong(v):
        idx[v] = low[v] = c[0]
        c[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in idx:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], idx[w])
        if low[v] == idx[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(comp)

    for v in edges:
        if v not in idx:
            strong(v)
    return out


def lengths(root):
    fns, files = [], []
    for d, _, fs in os.walk(root):
        for f in fs:
            if not f.endswith('.rs'):
                continue
            p = os.path.join(d, f)
            lines = open(p).read().split('\n')
            files.append((len(lines) - (lines[-1] == ''), p))
            i = 0
            while i < len(lines):
                m = re.match(r'^\s*(pub(\([^)]*\))?\s+)?(const\s+)?(unsafe\s+)?(extern "C"\s+)?fn\s+(\w+)', lines[i])
                if m:
                    depth, started, j = 0, False, i
                    while j < len(lines):
                        code = re.sub(r'//.*', '', lines[j])
                        code = re.sub(r'"(\\.|[^"\\])*"', '""', code)
                        code = re.sub(r"'(\\.|[^'\\])'", "''", code)
                        if not started and ';' in code and '{' not in code:
                            break
                        for ch in code:
                            if ch == '{':
                                depth += 1
                                started = True
                            elif ch == '}':
                                depth -= 1
                        if started and depth == 0:
                            break
                        j += 1
                    if started:
                        fns.append((j - i + 1, m.group(6), f'{p}:{i + 1}'))
                i += 1
    return sorted(fns, reverse=True), sorted(files, reverse=True)


ISO_DATE = re.compile(r'\b(19|20)\d\d-(0[1-9]|1[0-2])-(0[1-9]|[12]\d|3[01])\b')


def dated_comments(root):
    """Comment lines (`//`, `//!`, `///`, `/* */` lines and `#` lines of
    Python files) holding an ISO date, as (path:line, text)."""
    out = []
    for d, _, fs in os.walk(root):
        for f in sorted(fs):
            if not f.endswith(('.rs', '.py')):
                continue
            p = os.path.join(d, f)
            for i, line in enumerate(open(p, encoding='utf-8'), 1):
                if f.endswith('.py'):
                    k = line.find('#')
                    comment = line[k:] if k >= 0 else ''
                else:
                    code = re.sub(r'"(\\.|[^"\\])*"', '""', line)
                    k = code.find('//')
                    comment = code[k:] if k >= 0 else (line if line.lstrip().startswith(('*', '/*')) else '')
                if ISO_DATE.search(comment):
                    out.append((f'{p}:{i}', line.strip()))
    return out


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else 'src'
    files, edges = import_graph(root)
    bad = cycles(edges)
    for comp in bad:
        print('import cycle: ' + ' <-> '.join('/'.join(x) or 'lib' for x in comp))
    fns, sizes = lengths(root)
    long_fns = [f for f in fns if f[0] > MAX_FN]
    big = [f for f in sizes if f[0] > MAX_FILE]
    for n, name, loc in long_fns:
        print(f'function {name} ({loc}) is {n} lines; at most {MAX_FN}')
    for n, p in big:
        print(f'{p} is {n} lines; at most {MAX_FILE}')
    dated = dated_comments(root)
    for loc, text in dated:
        print(f'{loc}: a date in a comment (comments state facts; dated measurements go in results/): {text}')
    print(f'house: {len(files)} files, {sum(len(e) for e in edges.values())} imports, {len(bad)} cycles; '
          f'longest function {fns[0][1]} ({fns[0][2]}) {fns[0][0]} lines; largest file {sizes[0][1]} {sizes[0][0]} lines')
    sys.exit(1 if bad or long_fns or big or dated else 0)


if __name__ == '__main__':
    main()
