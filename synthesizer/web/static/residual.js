// The residual layer and the FAP reading in the browser, computed exactly as the synthesizer does,
// from its own numbers (the avatar's extras.ninebyte): protocol/residual.py and
// protocol/model/residual.py (a layered frame's channels laid over the expression model's FAPs),
// synthesizer/interpretation.py (FAP values as the analyzer measures them -> table amplitudes).
// No three.js here: plain numbers in, plain numbers out.

const interp = (x, xs, ys) => {
  if (x <= xs[0]) return ys[0];
  const last = xs.length - 1;
  if (x >= xs[last]) return ys[last];
  let i = 1;
  while (xs[i] < x) i++;
  const t = (x - xs[i - 1]) / (xs[i] - xs[i - 1]);
  return ys[i - 1] + t * (ys[i] - ys[i - 1]);
};

const matVec = (m, v) => m.map((row) => row.reduce((s, a, j) => s + a * v[j], 0));

/** One layered frame's channel values (null = not measured) from its residual bytes. */
export function channelValues(codes, layout, spec) {
  const channels = spec.layouts[String(layout)];
  if (!channels) throw new Error(`residual layout ${layout} is not known to this avatar`);
  return channels.map((c, i) => (codes[i] === spec.missing ? null : (codes[i] - c.zero) * c.step));
}

/** Map FAP -> value: the expression model's `rebuilt` FAPs with the frame's channels laid over them
 * (protocol.model.residual.apply_residual; a channel with a partner carries FAPs + partner, e.g. an
 * eye's closure = upper + lower lid, and sets its FAPs to the value less the partner). */
export function applyResidual(rebuilt, codes, layout, spec) {
  const channels = spec.layouts[String(layout)];
  const values = channelValues(codes, layout, spec);
  const out = new Map(rebuilt);
  const basis = spec.basis && spec.basis.layout === layout ? spec.basis : null;
  const direct = [];
  const coords = [];
  channels.forEach((c, i) => {
    const faps = c.faps ?? []; // a component's empty list does not survive the glTF's extras
    if (!faps.length) {
      coords.push(values[i] ?? 0);
      return;
    }
    const partner = c.partner ?? null;
    const expected = faps.reduce((s, n) => s + (rebuilt.get(n) ?? 0), 0) / faps.length
      + (partner === null ? 0 : rebuilt.get(partner) ?? 0);
    direct.push({ channel: c, faps, partner, value: values[i] ?? expected, measured: values[i] !== null });
  });
  if (basis) {
    Object.keys(basis.faps).map(Number).sort((a, b) => a - b).forEach((n) => {
      const row = basis.faps[String(n)];
      let v = (rebuilt.get(n) ?? 0) + row.mean;
      row.gain.forEach((g, d) => { v += g * direct[d].value; });
      row.components.forEach((w, j) => { v += row.scale * w * coords[j] * basis.component_scale[j]; });
      out.set(n, v);
    });
  }
  for (const { faps, partner, value, measured } of direct) {
    if (!basis && !measured) continue; // without a basis a missing channel leaves the model's FAPs
    const own = value - (partner === null ? 0 : out.get(partner) ?? 0); // after the partner is final
    faps.forEach((n) => out.set(n, own));
  }
  return out;
}

/** Map FAP -> the amplitude its table takes (synthesizer/interpretation.py FapInterpreter). */
export function interpret(fapValues, spec) {
  const out = new Map(fapValues);
  const m = new Map(spec.mouth.map((n) => [n, fapValues.get(n) ?? 0]));
  const lowerLip = Math.min(m.get(spec.lower_lip), -(m.get(spec.jaw) + m.get(spec.upper_lip)));
  const jaw = interp(Math.max(0, -lowerLip), spec.lip_drop, spec.jaw_grid);
  const targets = spec.rest.map((n, i) => (n === spec.lower_lip ? lowerLip : m.get(n))
    - interp(jaw, spec.jaw_grid, spec.jaw_effect[i]));
  const amplitudes = matVec(spec.solve, targets);
  out.set(spec.jaw, jaw);
  spec.rest.forEach((n, i) => out.set(n, amplitudes[i]));
  for (const [upper, lower] of spec.lids) {
    if (!out.has(upper)) continue;
    const shut = spec.shut - (out.get(lower) ?? 0);
    if (out.get(upper) > shut - spec.closed_gap) out.set(upper, shut);
  }
  return out;
}
