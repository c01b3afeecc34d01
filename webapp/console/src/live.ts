// /api/live: one WebSocket for the selected device, reconnecting; listeners by topic.
export type LiveMessage = { topic: string; device_id?: string; [k: string]: any };
type Listener = (m: LiveMessage) => void;

const listeners = new Set<Listener>();
const statusListeners = new Set<(open: boolean) => void>();
let socket: WebSocket | null = null;
let device: string | null = null;
let retry = 0;
let timer: number | undefined;
let open = false;
export const latest: { state: LiveMessage | null; job: LiveMessage | null } = { state: null, job: null };
(window as any).__rehapLive = latest;  // for the browser tests

export function onLive(listener: Listener): () => void {
  listeners.add(listener);
  return () => listeners.delete(listener);
}

export function onLiveStatus(listener: (open: boolean) => void): () => void {
  statusListeners.add(listener);
  return () => statusListeners.delete(listener);
}

export function isOpen(): boolean { return open; }

function setOpen(value: boolean): void {
  if (open === value) return;
  open = value;
  statusListeners.forEach((l) => l(value));
}

export function follow(deviceId: string | null): void {
  if (deviceId === device && socket) return;
  device = deviceId;
  latest.state = latest.job = null;
  stop();
  if (deviceId) connect();
}

function stop(): void {
  window.clearTimeout(timer);
  if (socket) { socket.onclose = null; socket.close(); socket = null; }
  setOpen(false);
}

function connect(): void {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const ws = new WebSocket(`${scheme}://${location.host}/api/live?devices=${encodeURIComponent(device!)}&state_hz=20`);
  socket = ws;
  ws.onopen = () => { retry = 0; setOpen(true); };
  ws.onmessage = (event) => {
    const message = JSON.parse(event.data) as LiveMessage;
    if (message.topic === "state") latest.state = message;
    else if (message.topic === "job") latest.job = message;
    listeners.forEach((l) => l(message));
  };
  ws.onclose = () => {
    socket = null;
    setOpen(false);
    retry = Math.min(retry + 1, 5);
    timer = window.setTimeout(connect, 300 * retry);
  };
}
