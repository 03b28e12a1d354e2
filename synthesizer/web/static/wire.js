// The wire format in the browser: the session header and the frames, as protocol/header.py and
// protocol/frame.py define them. The numbers that can change (sizes, field types, scales) come from
// the avatar's description (extras.ninebyte, written by synthesizer/gltf_export.py from those modules);
// the header's fixed offsets are the ones every protocol version keeps (protocol/header.py).

export class WireError extends Error {}

const hex = (bytes) => Array.from(bytes, (b) => b.toString(16).padStart(2, '0')).join('');

/** A session header's bytes (exactly one header) -> {version, flags, fps, fingerprint, sessionName, source, fields}. */
export function parseHeader(bytes, spec) {
  const fixed = spec.fixed_size;
  if (bytes.length < fixed) throw new WireError(`a session header needs ${fixed} bytes, got ${bytes.length}`);
  const magic = new TextDecoder().decode(bytes.subarray(0, 4));
  if (magic !== spec.magic) throw new WireError(`bad magic ${JSON.stringify(magic)}: not a ninebyte session`);
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const blockLength = view.getUint16(fixed - 2, true);
  if (fixed + blockLength !== bytes.length) {
    throw new WireError(`header declares ${fixed + blockLength} bytes, the message has ${bytes.length}`);
  }
  const fields = new Map();
  for (let pos = fixed; pos < bytes.length;) {
    if (pos + 3 > bytes.length) throw new WireError(`optional field at ${pos} is cut short`);
    const type = bytes[pos];
    const length = view.getUint16(pos + 1, true);
    if (pos + 3 + length > bytes.length) throw new WireError(`optional field ${type} overruns the header`);
    fields.set(type, bytes.subarray(pos + 3, pos + 3 + length));
    pos += 3 + length;
  }
  const text = (name) => {
    const value = fields.get(spec.fields[name]);
    return value === undefined ? null : new TextDecoder().decode(value);
  };
  const layered = fields.get(spec.fields.residual); // [layout, k]: frames are 9 + k bytes
  if (layered !== undefined && layered.length !== 2) throw new WireError('RESIDUAL field must be 2 bytes');
  return {
    version: bytes[4], flags: bytes[5], fps: view.getUint16(6, true) / 100,
    fingerprint: hex(bytes.subarray(8, 40)), sessionName: text('session_name'), source: text('source'),
    residual: layered === undefined ? null : { layout: layered[0], k: layered[1] }, fields,
  };
}

/** Decodes one session's frames: the 9-byte layout (protocol.frame.describe_layout), then the
 *  residual layer's k bytes when the header negotiated it (protocol/residual.py's channels). */
export class FrameDecoder {
  constructor(layout, residualSpec, residual) {
    this.layout = layout;
    this.residual = residual;
    this.size = layout.size + (residual ? residual.k : 0);
    if (residual) {
      this.channels = residualSpec.layouts[String(residual.layout)];
      if (!this.channels) throw new WireError(`residual layout ${residual.layout} is not known to this avatar`);
      this.missing = residualSpec.missing;
    }
  }

  /** The frame at bytes[offset .. offset + size] -> {probabilities[6], yaw, pitch, roll} (degrees). */
  decode(bytes, offset) {
    const { probabilities: p, angles: a } = this.layout;
    if (offset + this.size > bytes.length) throw new WireError(`a frame needs ${this.size} bytes`);
    const probabilities = new Array(p.count);
    let total = 0;
    for (let i = 0; i < p.count; i++) {
      const b = bytes[offset + p.offset + i];
      total += b;
      probabilities[i] = b / p.total;
    }
    if (total !== p.total) throw new WireError(`frame bytes sum to ${total}, expected ${p.total}`);
    const angle = {};
    a.names.forEach((name, i) => {
      const steps = (bytes[offset + a.offset + i] << 24) >> 24; // int8
      if (steps === a.invalid) throw new WireError(`${name} byte is ${a.invalid}`);
      angle[name] = (steps * a.max_deg) / a.max_steps; // multiply first, as protocol/frame.py does
    });
    const frame = { probabilities, yaw: angle.yaw, pitch: angle.pitch, roll: angle.roll, residual: null };
    if (this.residual) {
      const codes = bytes.subarray(offset + this.layout.size, offset + this.size);
      // value = (code - zero) * step, null where the analyzer measured nothing
      const values = this.channels.map((c, i) => (codes[i] === this.missing ? null : (codes[i] - c.zero) * c.step));
      frame.residual = { layout: this.residual.layout, codes: Array.from(codes), values };
    }
    return frame;
  }
}
