// The draco3d package ships no types; only createDecoderModule is used (bindpose.ts).
declare module "draco3d" {
  export function createDecoderModule(options?: Record<string, unknown>): Promise<unknown>;
  const _default: { createDecoderModule: typeof createDecoderModule };
  export default _default;
}
