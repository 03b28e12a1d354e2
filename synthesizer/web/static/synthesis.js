// The synthesis end in the browser: P(Theta) -> Eq. 11 amplitudes -> signed FAP values, computed
// exactly as protocol/model/synthesis.py's FapSynthesizer does, from its own numbers
// (FapSynthesizer.describe(), carried in the avatar's extras.ninebyte.synthesis): the amplitudes
// are linear in P(Theta) (one calibrated gain per FAP measure, zero at uniform = neutral).

export class Synthesis {
  constructor(map) {
    this.map = map;
    this.nMeasures = map.measures.length;
  }

  /** (n_measures) Eq. 11 amplitudes, FAPU, for six probabilities. */
  amplitudes(p) {
    const { amplitude, rounding } = this.map;
    const out = new Float64Array(this.nMeasures);
    for (let j = 0; j < this.nMeasures; j++) {
      let a = 0;
      for (let t = 0; t < p.length; t++) a += p[t] * amplitude[t][j];
      out[j] = Math.abs(a) < rounding ? 0 : a;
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
      values.set(fap, this.map.one_way[i] ? Math.max(v, 0) : v);
    });
    return values;
  }
}
