// Where the page's bytes come from: the synthesizer's WebSocket (synthesizer/web/server.py).
// The rest of the page only sees these callbacks, so another source (a broker's WebSocket) is
// another class with the same shape:
//   onSessions(list)             live sessions, oldest first: [{id, name, source, fps, opened_at, frames}]
//   onHeader(id, bytes)          the watched session's header, exactly as sent (Uint8Array)
//   onFrames(first, bytes)       consecutive frames' wire bytes, the first numbered `first`
//   onEnded(id, reason), onError(message), onStatus(text)
// and the page calls watch(id) / watch(null).

const RECONNECT_MS = [250, 500, 1000, 2000, 4000];

export class WebSocketTransport {
  constructor(url, handlers) {
    this.url = url;
    this.on = handlers;
    this.watching = null;
    this.state = 'idle'; // 'waiting' for the server's "watching", then 'header', then 'frames'
    this.bytes = 0; // payload bytes received for the watched session
    this.attempt = 0;
    this.connect();
  }

  connect() {
    const ws = new WebSocket(this.url);
    ws.binaryType = 'arraybuffer';
    ws.onopen = () => {
      this.attempt = 0;
      this.on.onStatus?.('connected');
      if (this.watching) this.watch(this.watching);
    };
    ws.onmessage = (event) => this.receive(event.data);
    ws.onclose = () => {
      this.on.onStatus?.('disconnected; reconnecting');
      const wait = RECONNECT_MS[Math.min(this.attempt++, RECONNECT_MS.length - 1)];
      setTimeout(() => this.connect(), wait);
    };
    this.ws = ws;
  }

  send(message) {
    if (this.ws.readyState === WebSocket.OPEN) this.ws.send(JSON.stringify(message));
  }

  watch(id) {
    this.watching = id;
    this.state = id ? 'waiting' : 'idle';
    this.seq = (this.seq ?? 0) + 1; // the server echoes it: an answer to an older request is not ours
    this.send({ watch: id, seq: this.seq });
  }

  receive(data) {
    if (typeof data === 'string') {
      this.control(JSON.parse(data));
      return;
    }
    // before the server's "watching": bytes of a session we no longer watch, still on their way
    if (this.state !== 'header' && this.state !== 'frames') return;
    const bytes = new Uint8Array(data);
    this.bytes += bytes.length;
    if (this.state === 'header') {
      this.state = 'frames';
      this.on.onHeader(this.watching, bytes);
    } else if (bytes.length >= 4) {
      const first = new DataView(data).getUint32(0, true);
      this.on.onFrames(first, bytes.subarray(4));
    }
  }

  control(message) {
    switch (message.type) {
      case 'sessions': this.on.onSessions(message.sessions); break;
      case 'watching':
        if (message.seq === this.seq && message.session === this.watching) {
          this.state = 'header';
          this.bytes = 0;
        } else {
          this.state = this.watching ? 'waiting' : 'idle'; // what follows answers an older request
        }
        break;
      case 'ended':
        if (message.session === this.watching) {
          this.watching = null;
          this.state = 'idle';
        }
        this.on.onEnded(message.session, message.reason);
        break;
      case 'error': this.on.onError(message.message); break;
      default: break;
    }
  }
}

// The subjects of protocol/broker.py (tests/integration/test_broker_viewer.py checks they agree).
export const BROKER_SUBJECTS = {
  session: (id) => `ninebyte.session.${id}`,
  opened: 'ninebyte.live.opened',
  closed: 'ninebyte.live.closed',
  list: 'ninebyte.live.list',
};
const LIST_WAIT_MS = 400; // every renderer answers a list request: gather them this long
const RELIST_MS = 5000; // and ask again this often (a killed renderer's sessions drop out)
const NATS_MODULE = '/vendor/nats.ws/esm/nats.js'; // npm nats.ws, pinned in package-lock.json

/** The same callbacks fed by a NATS broker's WebSocket listener instead of the synthesizer's: the live
 *  sessions from the renderers' lists and announcements, the watched session's header from its list
 *  entry, its frames from its own subject (protocol/broker.py: 'F' + u32 index + frames, 'E' + reason). */
export class NatsTransport {
  constructor(url, handlers, { token } = {}) {
    Object.assign(this, { url, on: handlers, token, live: new Map(), watching: null, sub: null, bytes: 0 });
    this.start();
  }

  async start() {
    let nats;
    try {
      nats = await import(NATS_MODULE);
      this.nc = await nats.connect({ servers: this.url, token: this.token, maxReconnectAttempts: -1,
        waitOnFirstConnect: true, reconnectTimeWait: 1000 });
    } catch (error) {
      this.on.onError?.(`cannot use the broker at ${this.url}: ${error.message}`);
      return;
    }
    this.createInbox = nats.createInbox;
    this.on.onStatus?.('connected to the broker');
    this.followStatus();
    const json = (msg) => JSON.parse(new TextDecoder().decode(msg.data));
    this.nc.subscribe(BROKER_SUBJECTS.opened, { callback: (err, msg) => { if (!err) this.opened(json(msg)); } });
    this.nc.subscribe(BROKER_SUBJECTS.closed, { callback: (err, msg) => { if (!err) this.closed(json(msg)); } });
    await this.relist();
    setInterval(() => this.relist(), RELIST_MS);
  }

  async followStatus() {
    for await (const s of this.nc.status()) {
      if (s.type === 'disconnect') this.on.onStatus?.('lost the broker; reconnecting');
      if (s.type === 'reconnect') { this.on.onStatus?.('connected to the broker'); this.relist(); }
    }
  }

  async relist() {
    const asked = Date.now() / 1000;
    const found = new Map();
    const inbox = this.createInbox();
    const sub = this.nc.subscribe(inbox, { callback: (err, msg) => {
      if (err) return;
      for (const s of JSON.parse(new TextDecoder().decode(msg.data)).sessions) found.set(s.id, s);
    } });
    this.nc.publish(BROKER_SUBJECTS.list, new Uint8Array(0), { reply: inbox });
    await new Promise((resolve) => setTimeout(resolve, LIST_WAIT_MS));
    sub.unsubscribe();
    for (const [id, s] of this.live) if (s.opened_at >= asked && !found.has(id)) found.set(id, s); // opened meanwhile
    this.live = found;
    this.announce();
  }

  opened(session) { this.live.set(session.id, session); this.announce(); }

  closed({ id, reason }) {
    if (this.live.delete(id)) this.announce();
    this.ended(id, reason);
  }

  announce() { this.on.onSessions([...this.live.values()].sort((a, b) => a.opened_at - b.opened_at)); }

  watch(id) {
    this.sub?.unsubscribe();
    Object.assign(this, { sub: null, watching: id, bytes: 0 });
    if (!id) return;
    const session = this.live.get(id);
    if (!session) { this.on.onError(`no live session ${id}`); return; }
    this.sub = this.nc.subscribe(BROKER_SUBJECTS.session(id), { callback: (err, msg) => { if (!err) this.receive(id, msg.data); } });
    const header = Uint8Array.from(atob(session.header), (c) => c.charCodeAt(0));
    this.bytes += header.length;
    this.on.onHeader(id, header);
  }

  receive(id, data) {
    if (id !== this.watching) return; // still on its way from a session we no longer watch
    if (data[0] === 0x46 && data.length > 5) { // 'F'
      this.bytes += data.length;
      this.on.onFrames(new DataView(data.buffer, data.byteOffset + 1, 4).getUint32(0, true), data.subarray(5));
    } else if (data[0] === 0x45) { // 'E'
      this.bytes += data.length;
      this.ended(id, new TextDecoder().decode(data.subarray(1)) || 'the analyzer finished');
    } // the header message ('9BYT...', there when we subscribed before it) repeats what the list entry gave
  }

  ended(id, reason) {
    if (id !== this.watching) return;
    this.sub?.unsubscribe();
    Object.assign(this, { sub: null, watching: null });
    this.on.onEnded(id, reason);
  }
}

/** ?nats=ws://HOST:PORT watches through that broker (a token, if it wants one, in the fragment:
 *  #token=...: never sent to a server or kept in its logs); otherwise the synthesizer's own WebSocket. */
export function openTransport(url, handlers) {
  const broker = new URLSearchParams(location.search).get('nats');
  if (!broker) return new WebSocketTransport(url, handlers);
  const token = new URLSearchParams(location.hash.slice(1)).get('token') ?? undefined;
  return new NatsTransport(broker, handlers, { token });
}
