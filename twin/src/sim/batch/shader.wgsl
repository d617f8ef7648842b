// The batched engine's kernel (issue 14): one invocation runs one seed of
// one case and update model, exactly as `lane.rs` does on the CPU, in f64
// (wgpu SHADER_F64; naga takes f64 without an `enable` directive). The
// constants, the offsets into `plan` and the polynomial functions come from
// the prelude `gpu.rs` writes before this text, from the same Rust values
// the CPU uses. Every expression keeps the CPU's operation order.

struct Est {
    x: vec2<f64>,
    p: vec3<f64>,
}

struct Upd {
    e: Est,
    ok: bool,
}

struct Event {
    tick: u32,
    sensor: u32,
    rising: u32,
    true_rate: f64,
}

@group(0) @binding(0) var<storage, read> plan: array<f64>;
@group(0) @binding(1) var<storage, read> seeds: array<f64>;
@group(0) @binding(2) var<storage, read> seed_keys: array<u32>;
@group(0) @binding(3) var<storage, read_write> nodes: array<f64>;
@group(0) @binding(4) var<storage, read_write> outs: array<f64>;
@group(0) @binding(5) var<uniform> batch: vec4<u32>;

fn finite(v: f64) -> bool {
    return abs(v) <= MAX_F64;
}

fn mulhilo(a: u32, b: u32) -> vec2<u32> {
    let al = a & 0xffffu;
    let ah = a >> 16u;
    let bl = b & 0xffffu;
    let bh = b >> 16u;
    let p0 = al * bl;
    let p1 = al * bh;
    let p2 = ah * bl;
    let p3 = ah * bh;
    let mid = (p0 >> 16u) + (p1 & 0xffffu) + (p2 & 0xffffu);
    let hi = p3 + (p1 >> 16u) + (p2 >> 16u) + (mid >> 16u);
    return vec2<u32>(hi, a * b);
}

fn philox(ctr: vec4<u32>, key: vec2<u32>) -> vec4<u32> {
    var c = ctr;
    var k = key;
    for (var r = 0u; r < 10u; r = r + 1u) {
        if (r > 0u) {
            k = vec2<u32>(k.x + PHILOX_W0, k.y + PHILOX_W1);
        }
        let h0 = mulhilo(PHILOX_M0, c.x);
        let h1 = mulhilo(PHILOX_M1, c.z);
        c = vec4<u32>(h1.x ^ c.y ^ k.x, h1.y, h0.x ^ c.w ^ k.y, h0.y);
    }
    return c;
}

fn ln_unit(u: f64) -> f64 {
    var m = u;
    var e = 0.0lf;
    loop {
        if (!(m < FRAC_1_SQRT_2)) {
            break;
        }
        m = m * 2.0lf;
        e = e + 1.0lf;
    }
    let s = (m - 1.0lf) / (m + 1.0lf);
    let s2 = s * s;
    let p = ln_poly(s2);
    return s * p - e * LN_2;
}

fn box_muller(w: vec4<u32>) -> vec2<f64> {
    let u1 = (f64(w.y >> 12u) * TWO_32 + f64(w.x) + 0.5lf) * TWO_M52;
    let hi = w.w >> 12u;
    let q = (hi + (1u << 17u)) >> 18u;
    let d_hi = i32(hi) - i32(q << 18u);
    let turns = (f64(d_hi) * TWO_32 + f64(w.z) + 0.5lf) * TWO_M52;
    let xq = turns * TAU;
    let x2 = xq * xq;
    let s = xq * sin_poly(x2);
    let c = cos_poly(x2);
    var cs: vec2<f64>;
    switch (q & 3u) {
        case 0u: { cs = vec2<f64>(c, s); }
        case 1u: { cs = vec2<f64>(-s, c); }
        case 2u: { cs = vec2<f64>(-c, -s); }
        default: { cs = vec2<f64>(s, -c); }
    }
    let r = sqrt(-2.0lf * ln_unit(u1));
    return vec2<f64>(r * cs.x, r * cs.y);
}

fn normal_pair(key: vec2<u32>, stream: u32, counter: u32) -> vec2<f64> {
    return box_muller(philox(vec4<u32>(counter, 0u, stream, 0u), key));
}

fn mat_vec(o: u32, v: vec2<f64>) -> vec2<f64> {
    return vec2<f64>(plan[o] * v.x + plan[o + 1u] * v.y, plan[o + 2u] * v.x + plan[o + 3u] * v.y);
}

fn rotate(z: vec2<f64>, r: vec2<f64>) -> vec2<f64> {
    return vec2<f64>(z.x * r.x - z.y * r.y, z.y * r.x + z.x * r.y);
}

// M P Mᵀ on the lower triangle, M row-major (m00, m01, m10, m11).
fn congruence(m00: f64, m01: f64, m10: f64, m11: f64, p: vec3<f64>) -> vec3<f64> {
    let t00 = m00 * p.x + m01 * p.y;
    let t01 = m00 * p.y + m01 * p.z;
    let t10 = m10 * p.x + m11 * p.y;
    let t11 = m10 * p.y + m11 * p.z;
    return vec3<f64>(t00 * m00 + t01 * m01, t10 * m00 + t11 * m01, t10 * m10 + t11 * m11);
}

fn predict(g: Est, tau: u32, u: f64) -> Est {
    let a = O_FA + 4u * tau;
    let b = O_FB + 2u * tau;
    let q = O_FQ + 4u * tau;
    let x = vec2<f64>(
        plan[a] * g.x.x + plan[a + 1u] * g.x.y + plan[b] * u,
        plan[a + 2u] * g.x.x + plan[a + 3u] * g.x.y + plan[b + 1u] * u,
    );
    let p = congruence(plan[a], plan[a + 1u], plan[a + 2u], plan[a + 3u], g.p);
    return Est(x, vec3<f64>(p.x + plan[q], p.y + plan[q + 2u], p.z + plan[q + 3u]));
}

fn gated(g: Est, c: vec2<f64>, y: f64, r: f64, gate: f64) -> bool {
    if (gate <= 0.0lf) {
        return false;
    }
    let pct = vec2<f64>(g.p.x * c.x + g.p.y * c.y, g.p.y * c.x + g.p.z * c.y);
    let s = c.x * pct.x + c.y * pct.y + r;
    let residual = y - (c.x * g.x.x + c.y * g.x.y);
    return !(s > 0.0lf && residual * residual / s <= gate);
}

fn update(g: Est, c: vec2<f64>, y: f64, r: f64) -> Upd {
    let pct = vec2<f64>(g.p.x * c.x + g.p.y * c.y, g.p.y * c.x + g.p.z * c.y);
    let s = c.x * pct.x + c.y * pct.y + r;
    if (!(finite(s) && s > 0.0lf)) {
        return Upd(g, false);
    }
    let residual = y - (c.x * g.x.x + c.y * g.x.y);
    let k = vec2<f64>(pct.x / s, pct.y / s);
    let x = vec2<f64>(g.x.x + k.x * residual, g.x.y + k.y * residual);
    var p = congruence(1.0lf - k.x * c.x, -(k.x * c.y), -(k.y * c.x), 1.0lf - k.y * c.y, g.p);
    if (r != 0.0lf) {
        p = vec3<f64>(p.x + k.x * k.x * r, p.y + k.y * k.x * r, p.z + k.y * k.y * r);
    }
    let e = Est(x, p);
    return Upd(e, finite(x.x + x.y + p.x + p.y + p.z));
}

struct Gain {
    j: vec4<f64>,
    ok: bool,
}

fn pinv_sym(p00: f64, p10: f64, p11: f64) -> Gain {
    let amax = max(max(abs(p00), abs(p10)), abs(p11));
    let eps = 1e-12lf * max(amax, MIN_POSITIVE);
    let tr = 0.5lf * (p00 + p11);
    let h = sqrt(0.25lf * (p00 - p11) * (p00 - p11) + p10 * p10);
    var o = vec4<f64>(0.0lf, 0.0lf, 0.0lf, 0.0lf);
    for (var i = 0u; i < 2u; i = i + 1u) {
        var lambda = tr + h;
        if (i == 1u) {
            lambda = tr - h;
        }
        if (abs(lambda) <= eps) {
            continue;
        }
        let v1 = vec2<f64>(p10, lambda - p00);
        let v2 = vec2<f64>(lambda - p11, p10);
        let n1 = v1.x * v1.x + v1.y * v1.y;
        let n2 = v2.x * v2.x + v2.y * v2.y;
        var v = v2;
        var nn = n2;
        if (n1 >= n2) {
            v = v1;
            nn = n1;
        }
        if (nn > 0.0lf) {
            v = vec2<f64>(v.x / sqrt(nn), v.y / sqrt(nn));
        } else if (p00 >= p11) {
            v = vec2<f64>(1.0lf, 0.0lf);
        } else {
            v = vec2<f64>(0.0lf, 1.0lf);
        }
        o = vec4<f64>(
            o.x + v.x * v.x / lambda,
            o.y + v.x * v.y / lambda,
            o.z + v.y * v.x / lambda,
            o.w + v.y * v.y / lambda,
        );
    }
    return Gain(o, finite(o.x) && finite(o.y) && finite(o.z) && finite(o.w));
}

// J = Z Aᵀ P⁻¹ (row-major j00, j01, j10, j11), as kalman::smoother_gain.
fn smoother_gain(z: vec3<f64>, tau: u32, p: vec3<f64>) -> Gain {
    let a = O_FA + 4u * tau;
    let r00 = plan[a] * z.x + plan[a + 1u] * z.y;
    let r01 = plan[a] * z.y + plan[a + 1u] * z.z;
    let r10 = plan[a + 2u] * z.x + plan[a + 3u] * z.y;
    let r11 = plan[a + 2u] * z.y + plan[a + 3u] * z.z;
    if (p.x > 0.0lf) {
        let l00 = sqrt(p.x);
        let l10 = p.y / l00;
        let d = p.z - l10 * l10;
        if (d > 0.0lf) {
            let l11 = sqrt(d);
            let y00 = r00 / l00;
            let y10 = (r10 - l10 * y00) / l11;
            let x10 = y10 / l11;
            let x00 = (y00 - l10 * x10) / l00;
            let y01 = r01 / l00;
            let y11 = (r11 - l10 * y01) / l11;
            let x11 = y11 / l11;
            let x01 = (y01 - l10 * x11) / l00;
            let j = vec4<f64>(x00, x10, x01, x11);
            if (finite(j.x) && finite(j.y) && finite(j.z) && finite(j.w)) {
                return Gain(j, true);
            }
        }
    }
    let pi = pinv_sym(p.x, p.y, p.z);
    if (!pi.ok) {
        return pi;
    }
    let t00 = pi.j.x * r00 + pi.j.y * r10;
    let t01 = pi.j.x * r01 + pi.j.y * r11;
    let t10 = pi.j.z * r00 + pi.j.w * r10;
    let t11 = pi.j.z * r01 + pi.j.w * r11;
    return Gain(vec4<f64>(t00, t10, t01, t11), true);
}

// Lane state (one seed per invocation).
var<private> lx: vec2<f64>;
var<private> ltick: u32;
var<private> hyst_prev: f64;
var<private> hyst_has_prev: bool;
var<private> hyst_sign: f64;
var<private> phasors: array<vec2<f64>, MAX_TONES>;
var<private> lg: Est;
var<private> n_nodes: u32;
var<private> events: array<Event, MAX_EVENTS>;
var<private> n_events: u32;
var<private> status: u32;
var<private> status_tick: u32;
var<private> track_sum: f64;
var<private> track_n: u32;
var<private> lane: u32;
var<private> n_tones: u32;
var<private> seed_base: u32;

fn fail(code: u32, tick: u32) {
    if (status == 0u) {
        status = code;
        status_tick = tick;
    }
}

fn tone(t: u32, f: u32) -> f64 {
    return seeds[seed_base + 1u + t * 11u + f];
}

fn node_at(k: u32, f: u32) -> u32 {
    return (lane * NODE_CAP + k) * NODE_STRIDE + f;
}

fn store(tick: u32, interval: u32, kind: f64, prior: Est, post: Est, true_rate: f64) {
    if (tick < FIRST_KEPT_TICK) {
        return;
    }
    if (n_nodes >= NODE_CAP) {
        fail(ERR_CAPACITY, tick);
        return;
    }
    let k = n_nodes;
    nodes[node_at(k, 0u)] = f64(tick);
    nodes[node_at(k, 1u)] = f64(interval);
    nodes[node_at(k, 2u)] = kind;
    nodes[node_at(k, 3u)] = prior.x.x;
    nodes[node_at(k, 4u)] = prior.x.y;
    nodes[node_at(k, 5u)] = prior.p.x;
    nodes[node_at(k, 6u)] = prior.p.y;
    nodes[node_at(k, 7u)] = prior.p.z;
    nodes[node_at(k, 8u)] = post.x.x;
    nodes[node_at(k, 9u)] = post.x.y;
    nodes[node_at(k, 10u)] = post.p.x;
    nodes[node_at(k, 11u)] = post.p.y;
    nodes[node_at(k, 12u)] = post.p.z;
    nodes[node_at(k, 13u)] = true_rate;
    n_nodes = k + 1u;
}

fn may_cross(end: vec2<f64>, u: f64) -> bool {
    let w2 = plan[P_ACCEL];
    let zw = plan[P_ACCEL + 1u];
    let gw2 = plan[P_ACCEL + 2u];
    let a0 = abs(-w2 * lx.x - zw * lx.y + gw2 * u);
    let a1 = abs(-w2 * end.x - zw * end.y + gw2 * u);
    let amax = max(a0, a1) + 2.0lf * gw2 * seeds[seed_base];
    let ts = f64(N) * plan[P_TICK_S];
    let margin = 0.25lf * amax * ts * ts;
    let lo = min(lx.x, end.x) - margin;
    let hi = max(lx.x, end.x) + margin;
    for (var l = 0u; l < N_LEVELS; l = l + 1u) {
        let level = plan[O_LEVELS + l];
        if (lo <= level && level <= hi) {
            return true;
        }
    }
    return false;
}

fn search(end: vec2<f64>, u: f64, noise: vec2<f64>) {
    var det = lx;
    var w: array<vec2<f64>, MAX_TONES>;
    for (var t = 0u; t < n_tones; t = t + 1u) {
        w[t] = phasors[t];
    }
    var prev = lx.x;
    for (var j = 1u; j <= N; j = j + 1u) {
        var d = 0.0lf;
        for (var t = 0u; t < n_tones; t = t + 1u) {
            d = d + tone(t, 0u) * w[t].y;
            w[t] = rotate(w[t], vec2<f64>(tone(t, 3u), tone(t, 4u)));
        }
        let f = mat_vec(P_PHI_TICK, det);
        det = vec2<f64>(f.x + plan[P_GAMMA_TICK] * (u + d), f.y + plan[P_GAMMA_TICK + 1u] * (u + d));
        var x = end;
        if (j != N) {
            let b = mat_vec(O_BRIDGE + 4u * j, noise);
            x = vec2<f64>(det.x + b.x, det.y + b.y);
        }
        for (var l = 0u; l < N_LEVELS; l = l + 1u) {
            let level = plan[O_LEVELS + l];
            let rising = prev <= level && level < x.x;
            let falling = prev > level && level >= x.x;
            if (rising || falling) {
                if (n_events >= MAX_EVENTS) {
                    fail(ERR_CAPACITY, ltick + j);
                    return;
                }
                events[n_events] = Event(ltick + j, l, select(0u, 1u, rising), x.y);
                n_events = n_events + 1u;
            }
        }
        prev = x.x;
    }
}

fn filter_period(u: f64, y: f64) {
    var cur = ltick - N;
    var g = lg;
    let update_kind = u32(plan[P_UPDATE]);
    if (update_kind != 0u) {
        for (var i = 0u; i < n_events; i = i + 1u) {
            let e = events[i];
            let tau = e.tick - cur;
            let prior = predict(g, tau, u);
            let level = plan[O_LEVELS + e.sensor];
            var ec = vec2<f64>(1.0lf, 0.0lf);
            var ey = level;
            var er = 0.0lf;
            if (update_kind == 2u) {
                let speed = plan[P_RATE_ROW] * prior.x.x + plan[P_RATE_ROW + 1u] * prior.x.y
                    + plan[P_RATE_INPUT] * u;
                er = speed * speed * plan[P_TICK_S] * plan[P_TICK_S] / 12.0lf;
                ec = vec2<f64>(plan[P_HALF_ROW], plan[P_HALF_ROW + 1u]);
                ey = level + plan[P_HALF_INPUT] * u;
            }
            // The event gate skips the event: no node, no update.
            if (gated(prior, ec, ey, er, plan[P_GATE])) {
                continue;
            }
            let up = update(prior, ec, ey, er);
            if (!up.ok) {
                fail(ERR_THRESHOLD_UPDATE, e.tick);
                return;
            }
            store(e.tick, tau, f64(2u * e.sensor + e.rising), prior, up.e, e.true_rate);
            g = up.e;
            cur = e.tick;
        }
    }
    let tau = ltick - cur;
    let prior = predict(g, tau, u);
    let up = update(prior, vec2<f64>(1.0lf, 0.0lf), y, plan[P_R_ANALOG]);
    if (!up.ok) {
        fail(ERR_ANALOG_UPDATE, ltick);
        return;
    }
    store(ltick, tau, -1.0lf, prior, up.e, lx.y);
    lg = up.e;
}

fn period(m: u32, key: vec2<u32>) {
    let k = m % NS;
    var u_nom = plan[O_FF + k];
    if (plan[P_CONTROL] == 1.0lf) {
        u_nom = plan[P_PD + 2u] * plan[O_FF + k] + plan[P_PD] * (plan[O_REF + k] - lg.x.x)
            + plan[P_PD + 1u] * (plan[O_REFRATE + k] - lg.x.y);
        if (!finite(u_nom)) {
            fail(ERR_PD, ltick);
            return;
        }
    }
    if (hyst_has_prev) {
        if (u_nom > hyst_prev) {
            hyst_sign = 1.0lf;
        } else if (u_nom < hyst_prev) {
            hyst_sign = -1.0lf;
        }
    }
    hyst_prev = u_nom;
    hyst_has_prev = true;
    let u_act = u_nom + hyst_sign * plan[P_HYSTERESIS];
    var noise = vec2<f64>(0.0lf, 0.0lf);
    if (plan[P_PLANT_NOISE] != 0.0lf) {
        noise = mat_vec(P_NOISE_CHOL, normal_pair(key, STREAM_PLANT, m));
    }
    let free = mat_vec(P_PHI_PERIOD, lx);
    var end = vec2<f64>(free.x + plan[P_GAMMA_PERIOD] * u_act, free.y + plan[P_GAMMA_PERIOD + 1u] * u_act);
    for (var t = 0u; t < n_tones; t = t + 1u) {
        let z = phasors[t];
        let a = tone(t, 0u);
        end = vec2<f64>(end.x + a * (z.y * tone(t, 7u) + z.x * tone(t, 8u)),
            end.y + a * (z.y * tone(t, 9u) + z.x * tone(t, 10u)));
    }
    end = vec2<f64>(end.x + noise.x, end.y + noise.y);
    n_events = 0u;
    if (N_LEVELS > 0u && may_cross(end, u_act)) {
        search(end, u_act, noise);
    }
    for (var t = 0u; t < n_tones; t = t + 1u) {
        phasors[t] = rotate(phasors[t], vec2<f64>(tone(t, 5u), tone(t, 6u)));
    }
    lx = end;
    ltick = ltick + N;
    let angle = end.x;
    if (!finite(angle) || abs(angle) > plan[P_LIMIT]) {
        fail(ERR_DIVERGED, ltick);
        return;
    }
    let y = plan[P_ANALOG_GAIN] * angle + plan[P_ANALOG_STD] * normal_pair(key, STREAM_ANALOG, m).x;
    filter_period(u_nom, y);
    let cycle = ltick / (N * NS);
    if (cycle >= FIRST_KEPT_CYCLE && cycle < CYCLES) {
        let r = plan[O_REF + (m + 1u) % NS];
        track_sum = track_sum + (angle - r) * (angle - r);
        track_n = track_n + 1u;
    }
}

fn out_at(i: u32) -> u32 {
    return lane * OUT_STRIDE + i;
}

fn finish() {
    if (n_nodes > 0u) {
        var xs = vec2<f64>(nodes[node_at(n_nodes - 1u, 8u)], nodes[node_at(n_nodes - 1u, 9u)]);
        nodes[node_at(n_nodes - 1u, 14u)] = xs.y;
        var k = n_nodes - 1u;
        loop {
            if (k == 0u) {
                break;
            }
            k = k - 1u;
            let nx = k + 1u;
            let tau = u32(nodes[node_at(nx, 1u)]);
            let z = vec3<f64>(nodes[node_at(k, 10u)], nodes[node_at(k, 11u)], nodes[node_at(k, 12u)]);
            let pn = vec3<f64>(nodes[node_at(nx, 5u)], nodes[node_at(nx, 6u)], nodes[node_at(nx, 7u)]);
            let gain = smoother_gain(z, tau, pn);
            if (!gain.ok) {
                fail(ERR_SMOOTHER, u32(nodes[node_at(k, 0u)]));
                return;
            }
            let j = gain.j;
            let dx = vec2<f64>(xs.x - nodes[node_at(nx, 3u)], xs.y - nodes[node_at(nx, 4u)]);
            let post = vec2<f64>(nodes[node_at(k, 8u)], nodes[node_at(k, 9u)]);
            xs = vec2<f64>(post.x + (j.x * dx.x + j.y * dx.y), post.y + (j.z * dx.x + j.w * dx.y));
            nodes[node_at(k, 14u)] = xs.y;
        }
    }
    var seen: array<vec2<u32>, SEEN_LEN>;
    for (var s = 0u; s < SEEN_LEN; s = s + 1u) {
        seen[s] = vec2<u32>(0xffffffffu, 0u);
    }
    for (var k = 0u; k < n_nodes; k = k + 1u) {
        let tick = u32(nodes[node_at(k, 0u)]);
        let cycle = tick / (N * NS);
        if (cycle >= CYCLES) {
            continue;
        }
        let kind = nodes[node_at(k, 2u)];
        var slot = (tick / N) % NS;
        if (kind >= 0.0lf) {
            let ki = u32(kind);
            var o = seen[ki];
            if (o.x == cycle) {
                o = vec2<u32>(cycle, o.y + 1u);
            } else {
                o = vec2<u32>(cycle, 0u);
            }
            seen[ki] = o;
            if (o.y >= MAX_OCC) {
                fail(ERR_OCCURRENCES, tick);
                return;
            }
            slot = NS + ki * MAX_OCC + o.y;
        }
        let rate = nodes[node_at(k, 13u)];
        outs[out_at(4u * slot)] = outs[out_at(4u * slot)] + (nodes[node_at(k, 9u)] - rate);
        outs[out_at(4u * slot + 1u)] = outs[out_at(4u * slot + 1u)] + (nodes[node_at(k, 14u)] - rate);
        outs[out_at(4u * slot + 2u)] = outs[out_at(4u * slot + 2u)] + rate;
        outs[out_at(4u * slot + 3u)] = outs[out_at(4u * slot + 3u)] + 1.0lf;
    }
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    lane = gid.x;
    if (lane >= batch.x) {
        return;
    }
    for (var i = 0u; i < OUT_STRIDE; i = i + 1u) {
        outs[out_at(i)] = 0.0lf;
    }
    let key = vec2<u32>(seed_keys[4u * lane], seed_keys[4u * lane + 1u]);
    n_tones = seed_keys[4u * lane + 2u];
    seed_base = lane * SEED_STRIDE;
    lx = vec2<f64>(plan[P_PLANT_X0], plan[P_PLANT_X0 + 1u]);
    ltick = 0u;
    hyst_has_prev = false;
    hyst_sign = 0.0lf;
    for (var t = 0u; t < n_tones; t = t + 1u) {
        phasors[t] = vec2<f64>(tone(t, 1u), tone(t, 2u));
    }
    lg = Est(vec2<f64>(plan[P_X0], plan[P_X0 + 1u]), vec3<f64>(plan[P_P0], plan[P_P0 + 1u], plan[P_P0 + 2u]));
    n_nodes = 0u;
    status = 0u;
    track_sum = 0.0lf;
    track_n = 0u;
    for (var m = 0u; m < TOTAL; m = m + 1u) {
        period(m, key);
        if (status != 0u) {
            break;
        }
    }
    if (status == 0u) {
        finish();
    }
    outs[out_at(4u * SLOTS)] = track_sum;
    outs[out_at(4u * SLOTS + 1u)] = f64(track_n);
    outs[out_at(4u * SLOTS + 2u)] = f64(status);
    outs[out_at(4u * SLOTS + 3u)] = f64(status_tick);
}
