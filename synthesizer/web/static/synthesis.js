// The synthesis end in the browser: P(Theta) -> Eq. 11 amplitudes -> signed FAP values, computed
// exactly as protocol/model/synthesis.py's FapSynthesizer does, from its own numbers
// (FapSynthesizer.describe(), carried in the avatar's extras.ninebyte.synthesis).

export class Synthesis {
  constructor(map) {
    this.map = map;
    this.nMeasures = map.measures.length;
    this.span = map.apex.map((row) => row.map((pa, j) => pa - map.neutral[j]));
  }

  /** (n_measures) Eq. 11 amplitudes, FAPU, for six probabilities. */
  amplitudes(p) {
    const { apex, neutral, f_max: fMax, min_span: minSpan, rounding } = this.map;
    let dominant = 0; // the first of equal maxima, as numpy's argmax
    for (let t = 1; t < p.length; t++) if (p[t] > p[dominant]) dominant = t;
    const out = new Float64Array(this.nMeasures);
    for (let j = 0; j < this.nMeasures; j++) {
      let pc = 0;
      for (let t = 0; t < p.length; t++) pc += p[t] * apex[t][j];
      const span = this.span[dominant][j];
      let rise = pc - neutral[j];
      if (!(rise > rounding)) rise = 0;
      const ratio = span >= minSpan ? rise / span : 0;
      out[j] = Math.min(Math.max(ratio, 0), 1) * fMax[dominant][j];
    }
    return out;
  }

  /** Map FAP number -> signed value (FAPU), for six probabilities. */
  fapValues(p) {
    const amplitudes = this.amplitudes(p);
    const values = new Map();
    this.map.fap_numbers.forEach((fap, i) => {
      let v = 0;
      for (let j = 0; j < this.nMeasures; j++) v += amplitudes[j] * this.map.combine[j][i];
      values.set(fap, v);
    });
    return values;
  }
}
