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
