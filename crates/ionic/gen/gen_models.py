#!/usr/bin/env python3
"""Generate the Rust right-hand sides of the ionic models from the reference CellML files.

Regenerate (from the repository root, with myokit installed in target/venv):

    target/venv/bin/python crates/ionic/gen/gen_models.py && cargo fmt -p ionic

This reads tests/reference/cellml/*.cellml (the repository's copies) with myokit's CellML importer (which only parses
the file into an expression tree) and prints every equation with our own Rust printer below, so the
Rust code is a direct, mechanical transcription of the CellML data. Per model it writes
crates/ionic/src/generated/<model>.rs with:

  * `<Name>Params`: every literal constant the equations need, as a named `pub f64` field, with the
    file's value in `Default` (so model variants are values);
  * `STATE_NAMES`, `INITIAL_STATE` (the file's initial state), `V_INDEX`, `STIM_AMPLITUDE`,
    `STIM_DURATION`;
  * `derivatives(&self, y, i_stim, dy)`: the full right-hand side;
  * `step(&self, y, dt, i_stim)`: one step of the scheme described below.

The file's hard-coded periodic stimulus is replaced by the input `i_stim` (A/F), multiplied by the
membrane capacitance where the file's currents are in pA (Courtemanche), so it still enters every
equation it entered in the file (dV/dt, and dK_i/dt in TP06 and ORd).

Scheme: for each state x whose right-hand side is affine in x itself, f = a + b x with a, b
independent of x (all gates in (x_inf - x)/tau or alpha (1 - x) - beta x form, but also e.g. R' of
TP06 and nca of ORd), the generator derives b symbolically and the step is the exponential
(Rush-Larsen) update x += f (exp(b dt) - 1) / b, exact for frozen a, b. Every other state (V and the
nonlinear concentrations) takes a forward Euler step. All right-hand sides use the state at the
start of the step. The list of Rush-Larsen states is written into the generated file.
"""
import os
import re
import sys

import myokit
import myokit.formats

HERE = os.path.dirname(os.path.abspath(__file__))
REF = os.path.join(HERE, '..', '..', '..', 'tests', 'reference', 'cellml')
OUT = os.environ.get('IONIC_GEN_OUT', os.path.join(HERE, '..', 'src', 'generated'))

RUST_KEYWORDS = {
    'as', 'break', 'const', 'continue', 'crate', 'else', 'enum', 'extern', 'false', 'fn', 'for',
    'if', 'impl', 'in', 'let', 'loop', 'match', 'mod', 'move', 'mut', 'pub', 'ref', 'return',
    'self', 'Self', 'static', 'struct', 'super', 'trait', 'true', 'type', 'unsafe', 'use', 'where',
    'while', 'async', 'await', 'dyn', 'abstract', 'become', 'box', 'do', 'final', 'macro',
    'override', 'priv', 'typeof', 'unsized', 'virtual', 'yield', 'try', 'gen', 'y', 'dy', 'dt',
    'i_stim', 'p',
}


def load(path):
    return myokit.formats.importer('cellml').model(path)


def ordmm_hssp(model):
    """ORd: write hssp = 1/(1+exp((v+89.1)/6.086)) as 1/(1+exp((v+hssV1+hssp_shift)/hssV2)).

    With hssV1 = 82.9, hssV2 = 6.086 and hssp_shift = 6.2 this is the file's equation (82.9 + 6.2 =
    89.1); it makes the Passini 2016 hssp (v + 78.5 + 6.2) / 6.22 a change of parameters only.
    """
    ina = model.get('INa')
    hssp = model.get('INa.hssp')
    old = hssp.rhs().code()
    assert old == '1 / (1 + exp((membrane.v + 89.1 [mV]) / 6.086 [mV]))', old
    shift = ina.add_variable('hssp_shift')
    shift.set_rhs(myokit.Number(6.2))
    hssp.set_rhs(myokit.parse_expression(
        '1 / (1 + exp((membrane.v + hssV1 + hssp_shift) / hssV2))', context=ina))
    model.validate()


MODELS = [
    # (module, Rust type prefix, cellml file, stimulus scale (A/F -> file unit) or None, hook)
    ('tp06', 'Tp06', 'ten_tusscher_model_2006_epi.cellml', None, None),
    ('courtemanche', 'Courtemanche', 'courtemanche_ramirez_nattel_1998.cellml', 'membrane.Cm', None),
    ('ohara2011', 'Ohara2011', 'ohara_rudy_2011_endo.cellml', None, ordmm_hssp),
]


class NonLinear(Exception):
    pass


class Gen:
    def __init__(self, model, stim_scale):
        self.m = model
        self.states = list(model.states())
        self.vstate = self.find_meta('membrane_voltage', 'membrane.V')
        self.stim = self.find_meta('membrane_stimulus_current', 'membrane.i_st')
        self.stim_scale = model.get(stim_scale) if stim_scale else None
        self.time = model.time()
        # Stimulus amplitude (file unit) and duration.
        comp = self.stim.parent()
        amp = dur = None
        for v in comp.variables():
            meta = v.meta.get('oxmeta', '')
            if meta == 'membrane_stimulus_current_amplitude' or v.name() == 'stim_amplitude':
                amp = v.eval()
            if meta == 'membrane_stimulus_current_duration' or v.name() == 'stim_duration':
                dur = v.eval()
        scale = self.stim_scale.eval() if self.stim_scale is not None else 1.0
        self.stim_amp = amp / scale
        self.stim_dur = dur
        self.names = {}
        self.assign_names()

    def find_meta(self, tag, fallback=None):
        # The oxmeta annotation where the file has one (Chaste's TP06 and ORd), else the name.
        for v in self.m.variables(deep=True):
            if v.meta.get('oxmeta', '') == tag:
                return v
        return self.m.get(fallback)

    def assign_names(self):
        count = {}
        allv = list(self.m.variables(deep=True))
        for v in allv:
            count[v.name()] = count.get(v.name(), 0) + 1
        for v in allv:
            n = v.name() if count[v.name()] == 1 else v.parent().name() + '_' + v.name()
            n = re.sub(r'[^A-Za-z0-9_]', '_', n)
            if n in RUST_KEYWORDS:
                n = n + '_'
            self.names[v.qname()] = n

    def nm(self, var):
        return self.names[var.qname()]

    # ----- dependency analysis -----
    def deps(self, var):
        """Variables referenced by var's rhs (Derivative references count as the state's rhs)."""
        if var is self.stim:
            return [self.stim_scale] if self.stim_scale is not None else []
        out = []
        # sorted: references() is a set, and the emitted order must not depend on hashing
        for ref in sorted(var.rhs().references(), key=lambda r: (r.var().qname(), type(r).__name__)):
            out.append(('d', ref.var()) if isinstance(ref, myokit.Derivative) else ('v', ref.var()))
        return out

    def order(self):
        """Topological order of the intermediate variables needed by the state derivatives."""
        seen = set()
        order = []

        def visit(var):
            if var.qname() in seen:
                return
            seen.add(var.qname())
            if var.is_state() or var is self.time:
                return
            if var is self.stim:
                if self.stim_scale is not None:
                    visit(self.stim_scale)
                order.append(var)
                return
            for kind, dv in self.deps(var):
                if kind == 'd':
                    # a derivative reference: its rhs is a dependency too
                    for k2, d2 in self.deps(dv):
                        visit(d2)
                else:
                    visit(dv)
            order.append(var)

        for s in self.states:
            for kind, dv in self.deps(s):
                visit(dv)
        return order

    def is_param(self, var):
        return (not var.is_state()) and var is not self.stim and isinstance(var.rhs(), myokit.Number)

    # ----- printing -----
    def num(self, x):
        s = repr(float(x))
        if s in ('inf', '-inf', 'nan'):
            raise ValueError(s)
        if not any(c in s for c in '.eE'):
            s += '.0'
        return '(' + s + ')' if s.startswith('-') else s

    def recv(self, e):
        # A method receiver: a bare literal needs its type (`2.0_f64.ln()`).
        if isinstance(e, myokit.Number):
            s = self.num(e.eval())
            return s[:-1] + '_f64)' if s.endswith(')') else s + '_f64'
        return self.ex(e)

    def ex(self, e):
        M = myokit
        if isinstance(e, M.Number):
            return self.num(e.eval())
        if isinstance(e, M.Name):
            v = e.var()
            if v is self.time:
                raise ValueError('time appears outside the stimulus: ' + str(e))
            return self.nm(v)
        if isinstance(e, M.Derivative):
            return 'd_' + self.nm(e.var())
        if isinstance(e, M.PrefixPlus):
            return self.ex(e[0])
        if isinstance(e, M.PrefixMinus):
            return '(-' + self.ex(e[0]) + ')'
        binop = {M.Plus: '+', M.Minus: '-', M.Multiply: '*', M.Divide: '/',
                 M.Equal: '==', M.NotEqual: '!=', M.More: '>', M.Less: '<',
                 M.MoreEqual: '>=', M.LessEqual: '<=', M.And: '&&', M.Or: '||'}
        for cls, op in binop.items():
            if type(e) is cls:
                return '(' + self.ex(e[0]) + ' ' + op + ' ' + self.ex(e[1]) + ')'
        if isinstance(e, M.Power):
            b, x = e[0], e[1]
            if x.is_literal() and float(x.eval()).is_integer() and abs(x.eval()) < 64:
                return self.recv(b) + '.powi(' + str(int(x.eval())) + ')'
            return self.recv(b) + '.powf(' + self.ex(x) + ')'
        if isinstance(e, M.Not):
            return '(!' + self.ex(e[0]) + ')'
        fn1 = {M.Sqrt: 'sqrt', M.Exp: 'exp', M.Sin: 'sin', M.Cos: 'cos', M.Tan: 'tan',
               M.ASin: 'asin', M.ACos: 'acos', M.ATan: 'atan', M.Floor: 'floor', M.Ceil: 'ceil',
               M.Abs: 'abs', M.Log10: 'log10'}
        for cls, f in fn1.items():
            if type(e) is cls:
                return self.recv(e[0]) + '.' + f + '()'
        if isinstance(e, M.Log):
            if len(e) == 1:
                return self.recv(e[0]) + '.ln()'
            return '(' + self.recv(e[0]) + '.ln() / ' + self.recv(e[1]) + '.ln())'
        if isinstance(e, M.If):
            return ('(if ' + self.ex(e._i) + ' { ' + self.ex(e._t) + ' } else { '
                    + self.ex(e._e) + ' })')
        if isinstance(e, M.Piecewise):
            ops = list(e)
            s = '(if ' + self.ex(ops[0]) + ' { ' + self.ex(ops[1]) + ' }'
            i = 2
            while i + 1 < len(ops):
                s += ' else if ' + self.ex(ops[i]) + ' { ' + self.ex(ops[i + 1]) + ' }'
                i += 2
            s += ' else { ' + self.ex(ops[-1]) + ' })'
            return s
        raise ValueError('unsupported expression ' + type(e).__name__ + ': ' + e.code())

    # ----- linearity in a state -----
    def depends_on(self, e, x, memo):
        for ref in e.references():
            v = ref.var()
            if v is x:
                return True
            if isinstance(ref, myokit.Derivative):
                if self.depends_on(v.rhs(), x, memo):
                    return True
                continue
            if v.is_state() or v is self.time or v is self.stim:
                continue
            q = v.qname()
            if q not in memo:
                memo[q] = False
                memo[q] = self.depends_on(v.rhs(), x, memo)
            if memo[q]:
                return True
        return False

    def coeff(self, e, x, memo):
        """Rust string of b in e = a + b x, None if b = 0; raises NonLinear."""
        M = myokit
        if not self.depends_on_expr(e, x, memo):
            return None
        if isinstance(e, M.Name):
            v = e.var()
            if v is x:
                return '1.0'
            return self.coeff(v.rhs(), x, memo)
        if isinstance(e, M.PrefixPlus):
            return self.coeff(e[0], x, memo)
        if isinstance(e, M.PrefixMinus):
            c = self.coeff(e[0], x, memo)
            return None if c is None else '(-' + c + ')'
        if type(e) in (M.Plus, M.Minus):
            c1 = self.coeff(e[0], x, memo)
            c2 = self.coeff(e[1], x, memo)
            op = '+' if type(e) is M.Plus else '-'
            if c1 is None:
                return c2 if op == '+' else '(-' + c2 + ')'
            if c2 is None:
                return c1
            return '(' + c1 + ' ' + op + ' ' + c2 + ')'
        if type(e) is M.Multiply:
            c1 = self.coeff(e[0], x, memo)
            c2 = self.coeff(e[1], x, memo)
            if c1 is not None and c2 is not None:
                raise NonLinear()
            if c1 is None:
                return '(' + self.ex(e[0]) + ' * ' + c2 + ')'
            return '(' + c1 + ' * ' + self.ex(e[1]) + ')'
        if type(e) is M.Divide:
            if self.depends_on_expr(e[1], x, memo):
                raise NonLinear()
            c1 = self.coeff(e[0], x, memo)
            return '(' + c1 + ' / ' + self.ex(e[1]) + ')'
        raise NonLinear()

    def depends_on_expr(self, e, x, memo):
        if isinstance(e, myokit.Name) and e.var() is x:
            return True
        return self.depends_on(e, x, memo)

    # ----- emission -----
    def emit(self, module, prefix, source):
        order = self.order()
        params = [v for v in order if self.is_param(v)]
        inter = [v for v in order if not self.is_param(v)]
        n = len(self.states)
        vidx = self.states.index(self.vstate)
        # Rush-Larsen coefficients
        rl = {}
        for s in self.states:
            if s is self.vstate:
                continue
            try:
                c = self.coeff(s.rhs(), s, {})
            except NonLinear:
                continue
            if c is not None:
                rl[s.qname()] = c
        pt = prefix + 'Params'
        L = []
        w = L.append
        w('// @generated by crates/ionic/gen/gen_models.py from ' + source + ' -- do not edit.')
        w('// Regenerate: target/venv/bin/python crates/ionic/gen/gen_models.py && cargo fmt -p ionic')
        w('#![allow(non_snake_case, unused_parens, clippy::all, clippy::pedantic)]')
        w('')
        w('/// Number of states.')
        w('pub const N_STATES: usize = %d;' % n)
        w('/// Index of the membrane potential.')
        w('pub const V_INDEX: usize = %d;' % vidx)
        w('/// Stimulus amplitude of the file (A/F, negative = depolarising).')
        w('pub const STIM_AMPLITUDE: f64 = %s;' % self.num(self.stim_amp))
        w('/// Stimulus duration of the file (ms).')
        w('pub const STIM_DURATION: f64 = %s;' % self.num(self.stim_dur))
        w('/// State names, `component.variable` as in the CellML file.')
        w('pub const STATE_NAMES: [&str; %d] = [' % n)
        for s in self.states:
            w('    "%s",' % s.qname())
        w('];')
        w('/// Initial state of the CellML file.')
        w('pub const INITIAL_STATE: [f64; %d] = [' % n)
        for s in self.states:
            w('    %s, // %s' % (self.num(s.initial_value(True)), s.qname()))
        w('];')
        w('/// States integrated with the exponential (Rush-Larsen) update; the others use forward Euler.')
        w('pub const RUSH_LARSEN: [bool; %d] = [' % n)
        for s in self.states:
            w('    %s, // %s' % ('true' if s.qname() in rl else 'false', s.qname()))
        w('];')
        w('')
        w('/// Every literal constant of the equations, named after the CellML variable.')
        w('#[derive(Clone, Debug, PartialEq)]')
        w('pub struct %s {' % pt)
        for v in params:
            unit = v.unit()
            w('    /// `%s`%s' % (v.qname(), (' [' + str(unit)[1:-1] + ']') if unit else ''))
            w('    pub %s: f64,' % self.nm(v))
        w('}')
        w('')
        w('impl Default for %s {' % pt)
        w('    fn default() -> Self {')
        w('        Self {')
        for v in params:
            w('            %s: %s,' % (self.nm(v), self.num(v.eval())))
        w('        }')
        w('    }')
        w('}')
        w('')

        def body(indent):
            out = []
            for i, s in enumerate(self.states):
                out.append(indent + 'let %s = y[%d];' % (self.nm(s), i))
            for v in params:
                out.append(indent + 'let %s = self.%s;' % (self.nm(v), self.nm(v)))
            for v in inter:
                if v is self.stim:
                    rhs = 'i_stim' + (' * ' + self.nm(self.stim_scale) if self.stim_scale is not None else '')
                else:
                    rhs = self.ex(v.rhs())
                out.append(indent + 'let %s = %s;' % (self.nm(v), rhs))
            # derivatives referenced by others come first in state order; simple: emit all, then
            for s in self.states:
                out.append(indent + 'let d_%s = %s;' % (self.nm(s), self.ex(s.rhs())))
            return out

        w('impl %s {' % pt)
        w('    /// Right-hand side dy/dt of all states at y with stimulus current i_stim (A/F).')
        w('    #[inline]')
        w('    pub fn derivatives(&self, y: &[f64], i_stim: f64, dy: &mut [f64]) {')
        w('        assert!(y.len() >= N_STATES && dy.len() >= N_STATES);')
        L.extend(body('        '))
        for i, s in enumerate(self.states):
            w('        dy[%d] = d_%s;' % (i, self.nm(s)))
        w('    }')
        w('')
        w('    /// dy/dt and, for the states marked in `RUSH_LARSEN`, b = d(dy_k/dt)/dy_k (0 elsewhere).')
        w('    #[inline]')
        w('    pub fn rates(&self, y: &[f64], i_stim: f64, dy: &mut [f64], b: &mut [f64]) {')
        w('        assert!(y.len() >= N_STATES && dy.len() >= N_STATES && b.len() >= N_STATES);')
        L.extend(body('        '))
        for i, s in enumerate(self.states):
            w('        dy[%d] = d_%s;' % (i, self.nm(s)))
            w('        b[%d] = %s;' % (i, rl.get(s.qname(), '0.0')))
        w('    }')
        w('')
        w('    /// One step of length dt: exponential update for the states marked in `RUSH_LARSEN`,')
        w('    /// forward Euler for the rest, all from the state at the start of the step.')
        w('    #[inline]')
        w('    pub fn step(&self, y: &mut [f64], dt: f64, i_stim: f64) {')
        w('        assert!(y.len() >= N_STATES);')
        L.extend(body('        '))
        for i, s in enumerate(self.states):
            q = s.qname()
            if q in rl:
                w('        y[%d] = %s + d_%s * crate::rl_factor(%s, dt);' % (i, self.nm(s), self.nm(s), rl[q]))
            else:
                w('        y[%d] = %s + dt * d_%s;' % (i, self.nm(s), self.nm(s)))
        w('    }')
        w('}')
        os.makedirs(OUT, exist_ok=True)
        path = os.path.join(OUT, module + '.rs')
        with open(path, 'w') as f:
            f.write('\n'.join(L) + '\n')
        print('%s: %d states (%d Rush-Larsen), %d parameters, %d intermediates -> %s' % (
            module, n, len(rl), len(params), len(inter), os.path.relpath(path)))


def check_derivative_order(gen):
    # Derivative references are emitted after all intermediates; forbid intermediates using them.
    for v in gen.order():
        if v is gen.stim:
            continue
        for ref in v.rhs().references():
            if isinstance(ref, myokit.Derivative):
                raise ValueError('intermediate %s references a derivative' % v.qname())


def main():
    only = sys.argv[1:]
    for module, prefix, fname, scale, hook in MODELS:
        if only and module not in only:
            continue
        model = load(os.path.join(REF, fname))
        if hook:
            hook(model)
        gen = Gen(model, scale)
        check_derivative_order(gen)
        gen.emit(module, prefix, 'tests/reference/cellml/' + fname)


if __name__ == '__main__':
    main()
