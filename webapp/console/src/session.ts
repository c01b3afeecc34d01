// Who is signed in, which device and patient are selected (kept across reloads).
import { get } from "./api";

export interface Me { name: string; role: string; via: string }
export interface Device { id: string; present: boolean; state: string | null; fault: any; femur_deg: number | null;
                          tibia_deg: number | null; job: any; last_seen_s: number | null }

export const session = {
  me: null as Me | null,
  device: localStorage.getItem("rehap_device") as string | null,
  patient: Number(localStorage.getItem("rehap_patient")) || null as number | null,
  devices: [] as Device[],
};

const deviceListeners = new Set<() => void>();
export function onDeviceChange(listener: () => void): () => void {
  deviceListeners.add(listener);
  return () => deviceListeners.delete(listener);
}

export function selectDevice(id: string | null): void {
  session.device = id;
  if (id) localStorage.setItem("rehap_device", id); else localStorage.removeItem("rehap_device");
  deviceListeners.forEach((l) => l());
}

export function selectPatient(id: number | null): void {
  session.patient = id;
  if (id) localStorage.setItem("rehap_patient", String(id)); else localStorage.removeItem("rehap_patient");
}

export function canDrive(): boolean { return session.me?.role === "therapist"; }

export async function refreshDevices(): Promise<Device[]> {
  session.devices = await get<Device[]>("/api/devices");
  if (!session.device && session.devices.length === 1) selectDevice(session.devices[0].id);
  return session.devices;
}
